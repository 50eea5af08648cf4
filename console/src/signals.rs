//! The signals that would end the supervisor: noted, not obeyed at once, so that the
//! supervisor stops the processes in order and still writes the whole report.
//!
//! Every catchable signal whose default action terminates the process is noted, not
//! only SIGINT and SIGTERM: a SIGHUP from a closed terminal or a stray SIGUSR1 would
//! otherwise end the supervisor on the spot and leave the loop flying without it.
//! SIGKILL and SIGSTOP cannot be caught; the loop processes notice a supervisor that
//! is gone on their own (`bus::SupervisorWatch`). The synchronous faults (SIGSEGV,
//! SIGBUS, SIGFPE, SIGILL, SIGABRT, SIGTRAP, SIGSYS) keep their default: after one,
//! nothing the process would still do can be trusted. SIGPIPE stays ignored, as the
//! Rust runtime sets it: a closed pipe is an error on the write that met it.

use std::sync::atomic::{AtomicI32, Ordering};

static RECEIVED: AtomicI32 = AtomicI32::new(0);

/// The signals [`install`] notes: all whose default action ends the process and that
/// a handler may catch, apart from the synchronous faults.
pub const NOTED: [libc::c_int; 13] = [
    libc::SIGHUP,
    libc::SIGINT,
    libc::SIGQUIT,
    libc::SIGTERM,
    libc::SIGUSR1,
    libc::SIGUSR2,
    libc::SIGALRM,
    libc::SIGVTALRM,
    libc::SIGPROF,
    libc::SIGXCPU,
    libc::SIGXFSZ,
    libc::SIGIO,
    libc::SIGPWR,
];

extern "C" fn note(signal: libc::c_int) {
    // Only an atomic store: async-signal-safe.
    RECEIVED.store(signal, Ordering::SeqCst);
}

/// Installs the handler for every signal of [`NOTED`].
pub fn install() {
    let handler = note as extern "C" fn(libc::c_int) as libc::sighandler_t;
    for signal in NOTED {
        // SAFETY: installing a handler that only stores to an atomic.
        unsafe {
            libc::signal(signal, handler);
        }
    }
}

/// The signal received since [`install`], if any.
pub fn received() -> Option<i32> {
    match RECEIVED.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}
