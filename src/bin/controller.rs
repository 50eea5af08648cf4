//! The `controller` executable: see `controller::process` for what it does.

#[global_allocator]
static ALLOCATOR: bus::node::CountingAllocator = bus::node::CountingAllocator;

fn main() -> std::process::ExitCode {
    controller::process::main()
}
