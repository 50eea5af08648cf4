//! `zenoh-loop ROLE`: one role of the loop as a zenoh peer process. Three of them
//! (plant, estimator, controller) fly the paper scenario over zenoh pub/sub, the
//! payloads in zenoh's shared memory, each process listening on its own Unix socket and
//! connected to the other two (peers do not relay since zenoh 1.9), multicast scouting
//! off. The plant writes the run's numbers as JSON (`peer_loop::PeerReport`).

use std::time::{Duration, Instant};

use anyhow::{anyhow, bail};
use clap::Parser;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Sample;
use zenoh::shm::{
    BlockOn, GarbageCollect, PosixShmProviderBackend, ShmProvider, ShmProviderBuilder,
};
use zenoh::{Config, Session, Wait};

use bus::Role;
use frames::{CommandFrame, Frame, MeasurementFrame};
use peer_loop::{wire, LoopArgs, PlantLink, StageLink, PATIENCE};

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
}

fn socket(id: &str, role: Role) -> String {
    format!(
        "unixsock-stream//tmp/quadloop-zenoh-{id}-{}.sock",
        role.as_str()
    )
}

fn session(id: &str, role: Role) -> anyhow::Result<Session> {
    let _ = std::fs::remove_file(format!("/tmp/quadloop-zenoh-{id}-{}.sock", role.as_str()));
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
        .map_err(|e| anyhow!("zenoh session of the {}: {e}", role.as_str()))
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

/// The estimator's or the controller's ports.
struct ZenohStage<'a> {
    input: FrameSubscriber,
    output: FramePublisher<'a>,
}

impl StageLink for ZenohStage<'_> {
    fn receive<F: Frame>(&mut self, wait: Duration) -> anyhow::Result<Option<F>> {
        match self.input.recv_timeout(wait) {
            Ok(Some(sample)) => frame_of(&sample).map(Some),
            Ok(None) => Ok(None),
            Err(e) => bail!("receive: {e}"),
        }
    }

    fn send<F: Frame>(&mut self, frame: &F) -> anyhow::Result<()> {
        self.output.publish(frame)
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
    args.run.place(args.role.as_str());
    let session = session(id, args.role)?;
    // Each role subscribes only once its own output has a subscriber, so that when the
    // plant's measurements have one the whole chain is routed.
    let stage = |input: &str, output: &str, awaited: &str| -> anyhow::Result<ZenohStage<'_>> {
        let output = FramePublisher::declare(&session, key(id, output))?;
        output.await_subscriber(awaited)?;
        let input = subscribe(&session, key(id, input))?;
        Ok(ZenohStage { input, output })
    };
    match args.role {
        // The stage's publisher lives through the linger: undeclared at once, it could
        // take the final frame with it unsent.
        Role::Controller => {
            let mut link = stage("estimate", "command", "plant")?;
            peer_loop::control(&scenario, &mut link)?;
            linger(&session)
        }
        Role::Estimator => {
            let mut link = stage("measurement", "estimate", "controller")?;
            peer_loop::estimate(&scenario, &mut link)?;
            linger(&session)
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
            peer_loop::write_report(&report, args.run.report.as_deref())
        }
    }
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    let result = run(&args);
    let _ = std::fs::remove_file(format!(
        "/tmp/quadloop-zenoh-{}-{}.sock",
        args.id,
        args.role.as_str()
    ));
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("zenoh-loop {}: {e:#}", args.role.as_str());
            std::process::ExitCode::FAILURE
        }
    }
}
