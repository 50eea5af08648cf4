//! The supervisor's console: every line it prints (`stdout_line!`, `stderr_line!`,
//! which every module uses instead of `println!` and `eprintln!`) and the progress
//! during a run: a bar on a terminal (elapsed, remaining, cycles, misses so far,
//! current p99), plain periodic lines otherwise (CI logs, pipes). Progress goes to
//! stderr so that stdout keeps only the run's summary.

/// `println!` that never panics: a line stdout cannot take is dropped ([`out`]).
#[macro_export]
macro_rules! stdout_line {
    ($($arg:tt)*) => {
        $crate::progress::out(format_args!($($arg)*))
    };
}

/// `eprintln!` that never panics: a line stderr cannot take is dropped ([`err`]).
#[macro_export]
macro_rules! stderr_line {
    ($($arg:tt)*) => {
        $crate::progress::err(format_args!($($arg)*))
    };
}

use std::io::{IsTerminal, Write};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

/// Prints one line on stdout.
pub fn out(line: std::fmt::Arguments<'_>) {
    console().send(Stream::Out, line);
}

/// Prints one line on stderr.
pub fn err(line: std::fmt::Arguments<'_>) {
    console().send(Stream::Err, line);
}

/// Waits until every line queued so far is written, or `limit` has passed (a console
/// nobody reads); the supervisor's last call before it exits.
pub fn flush(limit: Duration) {
    console().flush(limit);
}

/// Lines the console dropped because nobody read it (its queue was full).
pub fn lines_dropped() -> u64 {
    console().dropped.load(Ordering::Relaxed)
}

#[derive(Debug, Clone, Copy)]
enum Stream {
    Out,
    Err,
}

enum Job {
    Line(Stream, String),
    /// Answered once every line before it is written.
    Flush(mpsc::Sender<()>),
}

/// The supervisor's console. A write to a pipe or terminal that nobody reads blocks
/// (`supervisor run | less` paused, a harness reading only at the end), and a
/// supervisor blocked in a write stops supervising: no silence rule, no failsafe, no
/// record, while its loop flies on. So lines go through a bounded queue to a writer
/// thread, and a line the queue cannot take is dropped and counted instead.
struct Console {
    queue: Option<SyncSender<Job>>,
    dropped: AtomicU64,
}

/// Lines queued before the next is dropped: minutes of progress lines, and every
/// line of a run's closing report.
const QUEUE_LINES: usize = 1024;

fn console() -> &'static Console {
    static CONSOLE: OnceLock<Console> = OnceLock::new();
    CONSOLE.get_or_init(|| {
        Console::new(QUEUE_LINES, |jobs| {
            write_jobs(jobs, &mut std::io::stdout(), &mut std::io::stderr())
        })
    })
}

impl Console {
    /// A console whose writer thread runs `write` over the queue; without a thread
    /// (the system refused one), lines are written at once, as before.
    fn new(capacity: usize, write: impl FnOnce(Receiver<Job>) + Send + 'static) -> Self {
        let (queue, jobs) = mpsc::sync_channel(capacity);
        let spawned = std::thread::Builder::new()
            .name("console".into())
            .spawn(move || write(jobs));
        Self {
            queue: spawned.is_ok().then_some(queue),
            dropped: AtomicU64::new(0),
        }
    }

    fn send(&self, stream: Stream, line: std::fmt::Arguments<'_>) {
        let line = line.to_string();
        let Some(queue) = &self.queue else {
            write_to(
                stream,
                &line,
                &mut std::io::stdout(),
                &mut std::io::stderr(),
            );
            return;
        };
        if queue.try_send(Job::Line(stream, line)).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn flush(&self, limit: Duration) {
        let Some(queue) = &self.queue else {
            return;
        };
        let until = Instant::now() + limit;
        let (done, written) = mpsc::channel();
        let mut job = Job::Flush(done);
        loop {
            match queue.try_send(job) {
                Ok(()) => break,
                Err(TrySendError::Full(back)) if Instant::now() < until => {
                    job = back;
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(_) => return,
            }
        }
        let _ = written.recv_timeout(until.saturating_duration_since(Instant::now()));
    }
}

/// The writer thread's loop: each line to its stream, in the order queued.
fn write_jobs(jobs: Receiver<Job>, out: &mut impl Write, err: &mut impl Write) {
    for job in jobs {
        match job {
            Job::Line(stream, line) => write_to(stream, &line, out, err),
            Job::Flush(done) => {
                let _ = done.send(());
            }
        }
    }
}

/// `line` to the stream it was meant for.
fn write_to(stream: Stream, line: &str, out: &mut impl Write, err: &mut impl Write) {
    match stream {
        Stream::Out => write_line(out, line),
        Stream::Err => write_line(err, line),
    }
}

/// A console line is a report to whoever watches, not part of the run: `println!`
/// panics when the reader has gone (`supervisor sim | head -1`: EPIPE, since Rust
/// ignores SIGPIPE), which would end a run whose files are still to be written or
/// whose children are still flying. So a line that cannot be written is dropped; the
/// run's outcome is in its files and its exit code.
fn write_line(to: &mut impl Write, line: &str) {
    let _ = writeln!(to, "{line}").and_then(|()| to.flush());
}

pub struct Progress {
    bar: Option<ProgressBar>,
    total: u64,
    last_line: Instant,
    started: Instant,
}

/// How often the plain lines come.
const LINE_EVERY: Duration = Duration::from_secs(2);

impl Progress {
    pub fn new(total_cycles: u64) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::new(total_cycles);
            if let Ok(style) = ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} cycles, {msg} (eta {eta})",
            ) {
                bar.set_style(style.progress_chars("=> "));
            }
            bar
        });
        Self {
            bar,
            total: total_cycles,
            last_line: Instant::now(),
            started: Instant::now(),
        }
    }

    /// `cycles` recorded so far, `misses` so far, `p99_us` of the end-to-end latency.
    pub fn update(&mut self, cycles: u64, misses: u64, p99_us: f64) {
        match &self.bar {
            Some(bar) => {
                bar.set_position(cycles);
                bar.set_message(format!("{misses} misses, p99 {p99_us:.0} us"));
            }
            None => {
                if self.last_line.elapsed() >= LINE_EVERY {
                    self.last_line = Instant::now();
                    stderr_line!(
                        "run: {:.1} s, {cycles}/{} cycles, {misses} misses, p99 {p99_us:.0} us",
                        self.started.elapsed().as_secs_f64(),
                        self.total
                    );
                }
            }
        }
    }

    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reader that has gone, as a closed pipe is.
    struct Closed;

    impl Write for Closed {
        fn write(&mut self, _: &[u8]) -> std::io::Result<usize> {
            Err(std::io::ErrorKind::BrokenPipe.into())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Err(std::io::ErrorKind::BrokenPipe.into())
        }
    }

    #[test]
    fn a_line_to_a_closed_console_is_dropped_and_an_open_one_gets_it() {
        write_line(&mut Closed, "lost 1");
        let mut open = Vec::new();
        write_line(&mut open, "kept 2");
        assert_eq!(open, b"kept 2\n");
    }

    #[test]
    fn a_console_nobody_reads_never_blocks_the_writer_and_counts_what_it_dropped() {
        // The writer thread is stuck in its first write for good, as in a full pipe.
        let (release, stuck) = mpsc::channel::<()>();
        let (took, taken) = mpsc::channel::<()>();
        let console = Console::new(4, move |jobs| {
            let _first = jobs.recv();
            let _ = took.send(());
            let _ = stuck.recv();
        });
        console.send(Stream::Err, format_args!("line 0"));
        taken.recv().expect("the writer takes the first line");
        let (finished, done) = mpsc::channel();
        std::thread::spawn(move || {
            for i in 1..100 {
                console.send(Stream::Err, format_args!("line {i}"));
            }
            console.flush(Duration::from_millis(50));
            let _ = finished.send(console.dropped.load(Ordering::Relaxed));
        });
        // Returning at all is the property; 60 s only bounds a failing test.
        let dropped = done
            .recv_timeout(Duration::from_secs(60))
            .expect("the sender blocked on a console nobody reads");
        // One line taken by the stuck writer, four queued, the rest dropped.
        assert_eq!(dropped, 95);
        drop(release);
    }

    #[test]
    fn a_read_console_gets_every_line_in_order_once_flushed() {
        let (lines, written) = mpsc::channel();
        let console = Console::new(2, move |jobs| {
            let mut out = Vec::new();
            let mut err = Vec::new();
            write_jobs(jobs, &mut out, &mut err);
            let _ = lines.send((out, err));
        });
        console.send(Stream::Out, format_args!("a"));
        console.send(Stream::Err, format_args!("b"));
        console.flush(Duration::from_secs(60));
        console.send(Stream::Out, format_args!("c"));
        console.flush(Duration::from_secs(60));
        assert_eq!(console.dropped.load(Ordering::Relaxed), 0);
        drop(console);
        let (out, err) = written.recv().expect("the writer ends with the queue");
        assert_eq!(out, b"a\nc\n");
        assert_eq!(err, b"b\n");
    }
}
