//! `plant-rt`: the AMT plant as a real-time process of the HIL stack.
//!
//! Publishes the plant's sensors over iceoryx2 each tick and integrates with the controller's
//! answer; lock-step (deterministic) or real-time (fixed rate, deadline accounting). Usually
//! started by the `amt-hil` launcher together with `ctrl-rt`; see `--help` for every flag.

fn main() {
    std::process::exit(plant_rt::node::cli::main_with_args(std::env::args_os()));
}
