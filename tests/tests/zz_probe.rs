use hil_rt::alloc::{CountingAllocator, thread_allocations};
use plant_rt::{InitialCondition, PlantParams, SpeedTrace, Plant, PlantInputs};
#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;
#[test]
fn probe() {
    let params = PlantParams::default_embedded();
    let mut p = Plant::new(&params, &InitialCondition{gear:1, vehicle_speed_mps:5.0}, SpeedTrace::Constant(5.0)).unwrap();
    for _ in 0..10 { p.step(&PlantInputs::default(), 0.001); }
    let a=thread_allocations(); let s=p.sensors(); let b=thread_allocations();
    let _t = p.trace().target_mps(0.5); let c=thread_allocations();
    p.step(&PlantInputs::default(), 0.001); let d=thread_allocations();
    let _n = hil_rt::monotonic_now_ns(); let e=thread_allocations();
    eprintln!("sensors {} trace {} step {} now {} {:?}", b-a, c-b, d-c, e-d, s.engaged_gear);
    let names = ipc_types::ServiceNames::new("probe-x").unwrap();
    let ports = hil_rt::ipc::PlantPorts::open(&names).unwrap();
    let st = ipc_types::PlantState::default();
    for _ in 0..5 { ports.publish_state(st).unwrap(); }
    let f=thread_allocations(); ports.publish_state(st).unwrap(); let g=thread_allocations();
    let _ = ports.receive_command().unwrap(); let h=thread_allocations();
    ports.wait_command_event(std::time::Duration::from_micros(10)).unwrap(); let i=thread_allocations();
    eprintln!("publish {} receive {} wait {}", g-f, h-g, i-h);
    let cp = hil_rt::ipc::CtrlPorts::open(&names).unwrap();
    let hb = ipc_types::Heartbeat::default();
    for _ in 0..5 { cp.publish_heartbeat(hb).unwrap(); ports.publish_state(st).unwrap(); }
    mark();
    let j=thread_allocations(); cp.publish_heartbeat(hb).unwrap(); let k=thread_allocations();
    ports.publish_state(st).unwrap(); let l=thread_allocations();
    let _ = ports.publish_control(ipc_types::RunControl::default()); let m=thread_allocations();
    eprintln!("heartbeat(send_copy only) {} state(with subscriber, send+notify) {} control(send only, has sub) {}", k-j, l-k, m-l);
}

#[inline(never)]
#[unsafe(no_mangle)]
pub extern "C" fn zz_mark_here() { std::hint::black_box(()); }
fn mark() { zz_mark_here(); }
