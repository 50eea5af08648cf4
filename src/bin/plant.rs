//! The `plant` executable: see `plant::process` for what it does.

#[global_allocator]
static ALLOCATOR: bus::CountingAllocator = bus::CountingAllocator;

fn main() -> std::process::ExitCode {
    plant::process::main()
}
