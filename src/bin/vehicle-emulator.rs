//! The `vehicle-emulator` executable: see `mavlink_bridge::emulator_process`.

fn main() -> std::process::ExitCode {
    mavlink_bridge::emulator_process::main()
}
