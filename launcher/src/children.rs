//! The supervisor's child processes (the loop's roles, or the bench's ring nodes):
//! every child is reaped (an unreaped child is never seen as dead), and whatever is
//! still running when this is dropped is killed and reaped.

use std::process::{Child, ExitStatus};
use std::time::{Duration, Instant};

use serde::Serialize;

/// How one child ended.
#[derive(Debug, Clone, Serialize)]
pub struct ChildExit {
    pub role: String,
    pub pid: u32,
    /// Exit code, when it exited.
    pub code: Option<i32>,
    /// Signal number, when a signal ended it.
    pub signal: Option<i32>,
    /// The supervisor had to kill it at the end.
    pub killed_by_supervisor: bool,
}

/// Children by role, and the exits of those that ended.
#[derive(Default)]
pub struct Children {
    running: Vec<(String, Child)>,
    pub exits: Vec<ChildExit>,
}

impl Children {
    pub fn push(&mut self, role: &str, child: Child) {
        self.running.push((role.to_owned(), child));
    }

    /// Reaps every child that has ended; returns their exits (also kept in `exits`).
    pub fn reap(&mut self) -> Vec<ChildExit> {
        let mut ended = Vec::new();
        let mut i = 0;
        while i < self.running.len() {
            match self.running[i].1.try_wait() {
                Ok(Some(status)) => {
                    let (role, child) = self.running.remove(i);
                    let exit = child_exit(&role, child.id(), status, false);
                    ended.push(exit.clone());
                    self.exits.push(exit);
                }
                _ => i += 1,
            }
        }
        ended
    }

    pub fn pid_of(&self, role: &str) -> Option<u32> {
        self.running
            .iter()
            .find(|(r, _)| r == role)
            .map(|(_, c)| c.id())
    }

    /// Whether `role`'s child is stopped by a signal (SIGSTOP: state `T` in
    /// /proc/<pid>/stat); false if it is not running or cannot be read.
    pub fn is_stopped(&self, role: &str) -> bool {
        let Some(pid) = self.pid_of(role) else {
            return false;
        };
        std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .ok()
            // The state follows the command name's closing parenthesis, which may itself
            // hold spaces and parentheses: the last one ends it.
            .and_then(|stat| {
                stat.rsplit_once(')')
                    .map(|(_, rest)| rest.trim_start().starts_with('T'))
            })
            .unwrap_or(false)
    }

    pub fn pids(&self) -> Vec<u32> {
        self.running.iter().map(|(_, c)| c.id()).collect()
    }

    /// Waits up to `grace` for all to exit, then kills and reaps the rest.
    pub fn finish(&mut self, grace: Duration) {
        let until = Instant::now() + grace;
        while !self.running.is_empty() && Instant::now() < until {
            self.reap();
            std::thread::sleep(Duration::from_millis(5));
        }
        for (role, mut child) in self.running.drain(..) {
            let _ = child.kill();
            if let Ok(status) = child.wait() {
                self.exits.push(child_exit(&role, child.id(), status, true));
            }
        }
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        self.finish(Duration::from_millis(500));
    }
}

fn child_exit(role: &str, pid: u32, status: ExitStatus, killed: bool) -> ChildExit {
    use std::os::unix::process::ExitStatusExt;
    ChildExit {
        role: role.to_owned(),
        pid,
        code: status.code(),
        signal: status.signal(),
        killed_by_supervisor: killed,
    }
}
