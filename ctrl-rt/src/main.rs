//! `ctrl-rt`: the AMT transmission controller (TCU) as a process of the HIL stack.
//!
//! Answers the plant's states over iceoryx2 with motor voltages from the supervisory
//! controller and PID or MPC. Usually started by the `amt-hil` launcher with `plant-rt`;
//! see `--help` for every flag.

fn main() {
    std::process::exit(ctrl_rt::node::cli::main_with_args(std::env::args_os()));
}
