//! `can-bridge`: the AMT actuator bus on SocketCAN. `can-bridge ecu|gateway --spec <file>`
//! run the two bridge processes (usually started by `amt-hil --can <iface>`);
//! `busload`, `decode`, `print-dbc` are tools. See `--help`.

fn main() {
    std::process::exit(can_bridge::node::cli::main_with_args(std::env::args_os()));
}
