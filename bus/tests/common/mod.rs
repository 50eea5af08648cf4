//! What the bus's tests share.

use bus::RunId;

/// Runs `test` in a run of its own (`<label>-<pid>`), claimed as a supervisor claims
/// one (a bus joins no other), then removes that run's iceoryx2 files whether it
/// passed or panicked, and returns what it returned (a panic goes on with its own
/// message).
pub fn in_own_run<T>(label: &str, test: impl FnOnce(&RunId) -> T + std::panic::UnwindSafe) -> T {
    let run = RunId::new(&format!("{label}-{}", std::process::id())).expect("run id");
    // A run of this name left by an earlier process with the same pid.
    let _ = bus::remove_run_resources(&run);
    bus::claim_run(&run).expect("claim the test's run");
    let result = std::panic::catch_unwind(|| test(&run));
    let _ = bus::remove_run_resources(&run);
    result.unwrap_or_else(|panic| std::panic::resume_unwind(panic))
}
