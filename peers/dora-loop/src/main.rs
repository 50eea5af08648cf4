//! `dora-loop ROLE`: one role of the loop as a dora-rs node. The bench writes a
//! dataflow of three (plant -> estimator -> controller -> plant) and starts it with
//! `dora run`; each node places itself on the loop's core at real-time priority before
//! dora starts its threads, and the plant writes the run's numbers as JSON
//! (`peer_loop::PeerReport`).

use std::time::Duration;

use anyhow::{anyhow, bail};
use clap::Parser;
use dora_node_api::dora_core::config::DataId;
use dora_node_api::{DoraArray, DoraNode, Event, EventStream, MetadataParameters};

use bus::Role;
use frames::{CommandFrame, Frame, MeasurementFrame};
use peer_loop::{wire, LoopArgs, PlantLink, StageLink, PATIENCE};

#[derive(Parser)]
#[command(
    name = "dora-loop",
    about = "One role of the quadloop loop as a dora-rs node."
)]
struct Args {
    role: Role,
    #[command(flatten)]
    run: LoopArgs,
}

/// The role's output, as the dataflow names it.
fn output(role: Role) -> DataId {
    DataId::from(
        match role {
            Role::Plant => "measurement",
            Role::Estimator => "estimate",
            Role::Controller => "command",
        }
        .to_owned(),
    )
}

fn send<F: Frame>(node: &mut DoraNode, id: &DataId, frame: &F) -> anyhow::Result<()> {
    let bytes = wire::bytes(frame);
    node.send_output_raw(
        id.clone(),
        MetadataParameters::default(),
        bytes.len(),
        |buf| buf.copy_from_slice(bytes),
    )
    .map_err(|e| anyhow!("sending {id}: {e}"))
}

fn frame_of<F: Frame>(data: &DoraArray) -> anyhow::Result<F> {
    let bytes: &[u8] = data
        .try_into()
        .map_err(|e| anyhow!("an input that is not bytes: {e}"))?;
    wire::frame(bytes).map_err(|e| anyhow!("{e}"))
}

/// A node's ports: its event stream in, its one output out.
struct DoraStage {
    node: DoraNode,
    events: EventStream,
    output: DataId,
}

impl StageLink for DoraStage {
    /// Blocks in dora's own `recv` (its `recv_timeout` overshoots, see [`DoraPlant`]);
    /// the run is over for a stage when dora closes its input (its sender, upstream,
    /// has ended) or stops it, whatever `wait` says.
    fn receive<F: Frame>(&mut self, _wait: Duration) -> anyhow::Result<Option<F>> {
        loop {
            match self.events.recv() {
                Some(Event::Input { data, .. }) => return frame_of(&data).map(Some),
                Some(Event::InputClosed { .. } | Event::Stop(_)) | None => return Ok(None),
                Some(Event::Error(e)) => bail!("dora: {e}"),
                Some(_) => continue,
            }
        }
    }

    fn send<F: Frame>(&mut self, frame: &F) -> anyhow::Result<()> {
        send(&mut self.node, &self.output, frame)
    }
}

/// The plant's side: its output, and its commands as a receiving thread hands them
/// over. dora's own `recv_timeout` overshoots its timeout by up to 350 ms here
/// (measured: with timeouts of under a period, 1,370 of 2,000 waits of a 1 kHz run
/// ended over 5 ms late), which the plant's clock cannot have; a thread blocked in
/// dora's `recv` and a channel with an exact timeout keep the clock.
struct DoraPlant {
    node: DoraNode,
    commands: std::sync::mpsc::Receiver<anyhow::Result<CommandFrame>>,
    measurement: DataId,
}

impl DoraPlant {
    fn new(node: DoraNode, mut events: EventStream, measurement: DataId) -> Self {
        let (tx, commands) = std::sync::mpsc::channel();
        std::thread::spawn(move || loop {
            let item = match events.recv() {
                Some(Event::Input { data, .. }) => frame_of::<CommandFrame>(&data),
                Some(Event::Stop(_)) | None => return,
                Some(_) => continue,
            };
            if tx.send(item).is_err() {
                return;
            }
        });
        Self {
            node,
            commands,
            measurement,
        }
    }
}

impl PlantLink for DoraPlant {
    fn publish(&mut self, m: &MeasurementFrame) -> anyhow::Result<()> {
        send(&mut self.node, &self.measurement, m)
    }

    fn receive(&mut self, deadline_ns: Option<u64>) -> anyhow::Result<Option<CommandFrame>> {
        use std::sync::mpsc::RecvTimeoutError;
        let wait = match deadline_ns {
            Some(d) => Duration::from_nanos(d.saturating_sub(bus::now_ns())),
            None => PATIENCE,
        };
        match self.commands.recv_timeout(wait) {
            Ok(command) => command.map(Some),
            Err(RecvTimeoutError::Timeout) if deadline_ns.is_some() => Ok(None),
            Err(RecvTimeoutError::Timeout) => bail!("no command within {PATIENCE:?}"),
            Err(RecvTimeoutError::Disconnected) => bail!("the node's event stream closed"),
        }
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    let scenario = args.run.scenario()?;
    // Placed first: dora's threads, started with the node, inherit the core and the
    // priority, as everything of a quadloop process runs on its loop's core.
    args.run.place(args.role.as_str());
    let (node, events) =
        DoraNode::init_from_env().map_err(|e| anyhow!("joining the dataflow: {e}"))?;
    let output = output(args.role);
    match args.role {
        Role::Controller | Role::Estimator => {
            let mut link = DoraStage {
                node,
                events,
                output,
            };
            if args.role == Role::Controller {
                peer_loop::control(&scenario, &mut link)
            } else {
                peer_loop::estimate(&scenario, &mut link)
            }
        }
        Role::Plant => {
            // The other nodes' routes settle within dora's start-up handshake (500 ms).
            std::thread::sleep(Duration::from_secs(1));
            let mut link = DoraPlant::new(node, events, output);
            let report = peer_loop::fly("dora", &scenario, args.run.lockstep, &mut link)?;
            peer_loop::write_report(&report, args.run.report.as_deref())
        }
    }
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("dora-loop {}: {e:#}", args.role.as_str());
            std::process::ExitCode::FAILURE
        }
    }
}
