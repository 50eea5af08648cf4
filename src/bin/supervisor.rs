//! The `supervisor` executable: see `supervisor::cli` for what it does.

#[global_allocator]
static ALLOCATOR: bus::CountingAllocator = bus::CountingAllocator;

fn main() -> std::process::ExitCode {
    supervisor::cli::main()
}
