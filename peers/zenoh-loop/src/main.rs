//! `zenoh-loop ROLE`: one role of the loop as a zenoh peer process. Three of them
//! (plant, estimator, controller) fly the paper scenario over zenoh pub/sub, the
//! payloads in zenoh's shared memory, each process listening on its own Unix socket and
//! connected to the other two (peers do not relay since zenoh 1.9), multicast scouting
//! off. The plant writes the run's numbers as JSON (`peer_loop::PeerReport`).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context};
use clap::{Parser, ValueEnum};
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Sample;
use zenoh::shm::{
    BlockOn, GarbageCollect, PosixShmProviderBackend, ShmProvider, ShmProviderBuilder,
};
use zenoh::{Config, Session, Wait};

use frames::{CommandFrame, EstimateFrame, Frame, MeasurementFrame, FLAG_FINAL};
use peer_loop::{wire, LoopArgs, PlantLink};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Role {
    Plant,
    Estimator,
    Controller,
}

impl Role {
    const ALL: [Role; 3] = [Role::Plant, Role::Estimator, Role::Controller];

    fn name(self) -> &'static str {
        match self {
            Role::Plant => "plant",
            Role::Estimator => "estimator",
            Role::Controller => "controller",
        }
    }
}

#[derive(Parser)]
#[command(
    name = "zenoh-loop",
    about = "One role of the quadloop loop as a zenoh peer."
)]
struct Args {
    role: Role,
    #[command(flatten)]
    run: LoopArgs,
    /// The run's name: its sockets and key expressions are named after it.
    #[arg(long, default_value = "run")]
    id: String,
    /// Where the plant writes its report (JSON).
    #[arg(long)]
    report: Option<PathBuf>,
}

/// How long a role waits for the others: to connect, and (in lockstep) for an answer.
const PATIENCE: Duration = Duration::from_secs(10);

fn socket(id: &str, role: Role) -> String {
    format!(
        "unixsock-stream//tmp/quadloop-zenoh-{id}-{}.sock",
        role.name()
    )
}

fn session(id: &str, role: Role) -> anyhow::Result<Session> {
    let _ = std::fs::remove_file(format!("/tmp/quadloop-zenoh-{id}-{}.sock", role.name()));
    let others: Vec<String> = Role::ALL
        .iter()
        .filter(|r| **r != role)
        .map(|r| format!("\"{}\"", socket(id, *r)))
        .collect();
    let mut c = Config::default();
    let set = |c: &mut Config, key: &str, value: &str| {
        c.insert_json5(key, value)
            .map_err(|e| anyhow!("zenoh config {key} = {value}: {e}"))
    };
    set(&mut c, "mode", "\"peer\"")?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    set(
        &mut c,
        "listen/endpoints",
        &format!("[\"{}\"]", socket(id, role)),
    )?;
    set(
        &mut c,
        "connect/endpoints",
        &format!("[{}]", others.join(",")),
    )?;
    set(&mut c, "transport/shared_memory/enabled", "true")?;
    zenoh::open(c)
        .wait()
        .map_err(|e| anyhow!("zenoh session of the {}: {e}", role.name()))
}

fn key(id: &str, topic: &str) -> String {
    format!("quadloop/{id}/{topic}")
}

/// A publisher of frames in zenoh's shared memory.
struct FramePublisher<'a> {
    publisher: Publisher<'a>,
    shm: ShmProvider<PosixShmProviderBackend>,
}

impl<'a> FramePublisher<'a> {
    fn declare(session: &'a Session, key: String) -> anyhow::Result<Self> {
        let publisher = session
            .declare_publisher(key)
            .congestion_control(CongestionControl::Block)
            .express(true)
            .priority(Priority::RealTime)
            .wait()
            .map_err(|e| anyhow!("publisher: {e}"))?;
        let shm = ShmProviderBuilder::default_backend(1 << 20)
            .wait()
            .map_err(|e| anyhow!("shared memory provider: {e}"))?;
        Ok(Self { publisher, shm })
    }

    fn publish<F: Frame>(&self, frame: &F) -> anyhow::Result<()> {
        let bytes = wire::bytes(frame);
        let mut buffer = self
            .shm
            .alloc(bytes.len())
            .with_policy::<BlockOn<GarbageCollect>>()
            .wait()
            .map_err(|e| anyhow!("shared memory: {e:?}"))?;
        buffer.copy_from_slice(bytes);
        self.publisher
            .put(buffer)
            .wait()
            .map_err(|e| anyhow!("put: {e}"))
    }

    /// Waits until a subscriber matches, so that nothing is sent before its route.
    fn await_subscriber(&self, what: &str) -> anyhow::Result<()> {
        let since = Instant::now();
        loop {
            let matching = self
                .publisher
                .matching_status()
                .wait()
                .map_err(|e| anyhow!("matching status: {e}"))?;
            if matching.matching() {
                return Ok(());
            }
            if since.elapsed() > PATIENCE {
                bail!("no {what} subscribed within {PATIENCE:?}");
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

type FrameSubscriber = Subscriber<zenoh::handlers::FifoChannelHandler<Sample>>;

fn subscribe(session: &Session, key: String) -> anyhow::Result<FrameSubscriber> {
    session
        .declare_subscriber(key)
        .wait()
        .map_err(|e| anyhow!("subscriber: {e}"))
}

fn frame_of<F: Frame>(sample: &Sample) -> anyhow::Result<F> {
    wire::frame(&sample.payload().to_bytes()).map_err(|e| anyhow!("{e}"))
}

/// The next frame, waiting up to `patience`; an error if none comes.
fn next<F: Frame>(subscriber: &FrameSubscriber, patience: Duration) -> anyhow::Result<F> {
    match subscriber.recv_timeout(patience) {
        Ok(Some(sample)) => frame_of(&sample),
        Ok(None) => bail!("nothing received within {patience:?}"),
        Err(e) => bail!("receive: {e}"),
    }
}

struct ZenohPlant<'a> {
    measurements: FramePublisher<'a>,
    commands: FrameSubscriber,
}

impl PlantLink for ZenohPlant<'_> {
    fn publish(&mut self, m: &MeasurementFrame) -> anyhow::Result<()> {
        self.measurements.publish(m)
    }

    fn receive(&mut self, deadline_ns: Option<u64>) -> anyhow::Result<Option<CommandFrame>> {
        let wait = match deadline_ns {
            Some(d) => Duration::from_nanos(d.saturating_sub(bus::now_ns())),
            None => PATIENCE,
        };
        match self.commands.recv_timeout(wait) {
            Ok(Some(sample)) => frame_of(&sample).map(Some),
            Ok(None) if deadline_ns.is_some() => Ok(None),
            Ok(None) => bail!("no command within {PATIENCE:?}"),
            Err(e) => bail!("receive: {e}"),
        }
    }
}

/// After the final frame: the session stays a moment so that zenoh sends what was put
/// (a session closed at once can drop it), then closes.
fn linger(session: &Session) -> anyhow::Result<()> {
    std::thread::sleep(Duration::from_millis(100));
    session
        .close()
        .wait()
        .map_err(|e| anyhow!("closing the session: {e}"))
}

fn run(args: &Args) -> anyhow::Result<()> {
    let scenario = args.run.scenario()?;
    let id = &args.id;
    // Placed first: zenoh's own threads, started with the session, inherit the core
    // and the priority, as everything of a quadloop process runs on its loop's core.
    args.run.place(args.role.name());
    let session = session(id, args.role)?;
    // Each role subscribes only once its own output has a subscriber, so that when the
    // plant's measurements have one the whole chain is routed.
    match args.role {
        Role::Controller => {
            let mut commander = peer_loop::commander(&scenario)?;
            let commands = FramePublisher::declare(&session, key(id, "command"))?;
            commands.await_subscriber("plant")?;
            let estimates = subscribe(&session, key(id, "estimate"))?;
            loop {
                let e: EstimateFrame = next(&estimates, PATIENCE)?;
                let mut c = commander.command(&e);
                c.header.publish_time_ns = bus::now_ns();
                commands.publish(&c)?;
                if e.header.flags & FLAG_FINAL != 0 {
                    return linger(&session);
                }
            }
        }
        Role::Estimator => {
            let mut estimator = peer_loop::estimator(&scenario)?;
            let estimates = FramePublisher::declare(&session, key(id, "estimate"))?;
            estimates.await_subscriber("controller")?;
            let measurements = subscribe(&session, key(id, "measurement"))?;
            loop {
                let m: MeasurementFrame = next(&measurements, PATIENCE)?;
                if let Some(mut e) = estimator.answer(&m) {
                    e.header.publish_time_ns = bus::now_ns();
                    estimates.publish(&e)?;
                }
                if m.header.flags & FLAG_FINAL != 0 {
                    return linger(&session);
                }
            }
        }
        Role::Plant => {
            let commands = subscribe(&session, key(id, "command"))?;
            let measurements = FramePublisher::declare(&session, key(id, "measurement"))?;
            measurements.await_subscriber("estimator")?;
            // The routes are declared; give the chain's last declarations a moment to
            // settle on every peer before the clock starts.
            std::thread::sleep(Duration::from_millis(200));
            let mut link = ZenohPlant {
                measurements,
                commands,
            };
            let report = peer_loop::fly("zenoh", &scenario, args.run.lockstep, &mut link)?;
            let text = serde_json::to_string(&report)?;
            match &args.report {
                Some(path) => std::fs::write(path, text)
                    .with_context(|| format!("writing {}", path.display()))?,
                None => println!("{text}"),
            }
            Ok(())
        }
    }
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    let result = run(&args);
    let _ = std::fs::remove_file(format!(
        "/tmp/quadloop-zenoh-{}-{}.sock",
        args.id,
        args.role.name()
    ));
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("zenoh-loop {}: {e:#}", args.role.name());
            std::process::ExitCode::FAILURE
        }
    }
}
