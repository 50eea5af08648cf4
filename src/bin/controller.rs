//! The `controller` executable: see `controller::process` for what it does.

#[global_allocator]
static ALLOCATOR: bus::CountingAllocator = bus::CountingAllocator;

fn main() -> std::process::ExitCode {
    controller::process::main()
}
