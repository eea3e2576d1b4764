use plant_rt::*;
use std::time::Instant;

#[test]
fn scratch() {
    let p = PlantParams::default_embedded();
    let mut plant = Plant::new(&p, &InitialCondition { gear: 1, vehicle_speed_mps: 5.0 }, SpeedTrace::Constant(5.0)).unwrap();
    let hold = plant.holding_voltage_v(0);
    println!("hold clutch {hold} select {} shift {}", plant.holding_voltage_v(1), plant.holding_voltage_v(2));
    let mut inp = PlantInputs { voltage_v: [hold, 0.0, 0.0], torque_cut: false };
    let t0 = Instant::now();
    for k in 0..5000 {
        plant.step(&inp, 1e-3);
        if k % 500 == 0 {
            let s = plant.state();
            println!("t {:.3} v {:.4} xcl {:.6} i {:.3} clutch {:?} T {:.2} tw {:.5} ped {:.3} gear {} we {:.3} wi {:.3}", s.time_s, s.vehicle.speed_mps, s.actuators[0].position_m, s.actuators[0].motor.current_a, s.clutch.mode, s.clutch.torque_n_m, s.shafts.twist_rad, s.driver.pedals.accel, s.shafts.engaged_gear, s.shafts.engine_rad_s, s.shafts.input_rad_s);
        }
    }
    println!("5000 ticks {:?}", t0.elapsed());
    // Crude shift 1->2: cut torque, open clutch, shift out, select, shift in, close.
    let phases: [(&str, [f64; 3], bool, f64); 6] = [
        ("cut", [hold, 0.0, 0.0], true, 0.15),
        ("open", [-6.0, 0.0, 0.0], true, 0.2),
        ("out", [-1.0, 0.0, -6.0], true, 0.3),
        ("select", [-1.0, 4.0, 0.0], true, 0.3),
        ("in", [-1.0, 0.0, 6.0], true, 0.4),
        ("close", [8.0, 0.0, 0.5], true, 0.3),
    ];
    for (name, v, cut, dur) in phases {
        inp = PlantInputs { voltage_v: v, torque_cut: cut };
        let n = (dur / 1e-3) as usize;
        for k in 0..n {
            plant.step(&inp, 1e-3);
            let s = plant.state();
            if k % 25 == 0 || k == n - 1 {
                println!("{name} t {:.3} x [{:.5} {:.5} {:.5}] i [{:.2} {:.2} {:.2}] cl {:?} T {:.1} sl {:?} sync {} slipB {:.2} Fax {:.0} gear {} v {:.3} latched {:?}", s.time_s, s.actuators[0].position_m, s.actuators[1].position_m, s.actuators[2].position_m, s.actuators[0].motor.current_a, s.actuators[1].motor.current_a, s.actuators[2].motor.current_a, s.clutch.mode, s.clutch.torque_n_m, s.sleeves.map(|x| x.phase), s.sleeves[1].synchronized, s.sleeves[1].slip_rad_s, s.sleeves[1].axial_force_n, s.shafts.engaged_gear, s.vehicle.speed_mps, s.selector.latched_gate);
            }
        }
    }
    let t0 = Instant::now();
    for _ in 0..100_000 { plant.step(&inp, 1e-3); }
    println!("100k ticks {:?}", t0.elapsed());
}
