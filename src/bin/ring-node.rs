//! The `ring-node` executable: one node of the bench's bare ring, started by
//! `supervisor bench` and its rate probe (see `quadloop_bench::ring_node`).

use std::process::ExitCode;

use clap::Parser;

#[global_allocator]
static ALLOCATOR: bus::CountingAllocator = bus::CountingAllocator;

/// One node of the bench's bare ring (the bench passes exactly these flags).
#[derive(Debug, Parser)]
#[command(name = "ring-node", version)]
struct Cli {
    #[command(flatten)]
    node: quadloop_bench::RingNodeArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match quadloop_bench::ring_node(&cli.node) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
