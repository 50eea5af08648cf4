//! The `mavlink-bridge` executable: see `mavlink_bridge::process` for what it does.

#[global_allocator]
static ALLOCATOR: bus::CountingAllocator = bus::CountingAllocator;

fn main() -> std::process::ExitCode {
    mavlink_bridge::process::main()
}
