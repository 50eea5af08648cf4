//! The `estimator` executable: see `estimator::process` for what it does.

#[global_allocator]
static ALLOCATOR: bus::CountingAllocator = bus::CountingAllocator;

fn main() -> std::process::ExitCode {
    estimator::process::main()
}
