//! A live job as ROS 2 topics: the bridge starts the job with its user's token (and holds its
//! lease), declares a ROS 2 node, and until the job ends publishes what the job publishes and
//! steers it with what ROS 2 nodes publish. The topics are the node's private ones
//! (`/<namespace>/<node>/…`; [`TOPICS`] lists them with their types).

use crate::graph::Qos;
use crate::msgs::{
    Float32, Header, MultiArrayDimension, MultiArrayLayout, Point, PointStamped, PolarState, SpikeBatch, StringMessage,
    Time, UInt32MultiArray,
};
use crate::node::{Node, NodeError, Subscription};
use s2_client::{ClientError, JobService, LiveSender, ZenohClient};
use s2_proto::live::{Inject, LiveInput, Radius, SeqGenControl, SeqGenDirection, Speed};
use s2_proto::service::{JobStatus, Submission};
use s2_proto::{codec, Model};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The bridge's topics: (name, ROS 2 type, direction, what it carries). Inputs marked "seqgen"
/// exist for a sequence-generator job, "input" with an input population.
pub const TOPICS: &[(&str, &str, &str, &str)] = &[
    (
        "~/polar",
        "geometry_msgs/msg/PointStamped",
        "out",
        "the decoded point r·(cos φ, sin φ), stamped with the wall clock",
    ),
    (
        "~/polar_state",
        "s2gate_msgs/msg/PolarState",
        "out",
        "the same state with the job's step, the active node, φ and r",
    ),
    (
        "~/spike_counts",
        "std_msgs/msg/UInt32MultiArray",
        "out",
        "per batch: [step_start, step_end, spikes of each population]",
    ),
    ("~/spikes", "s2gate_msgs/msg/SpikeBatch", "out", "per batch: every recorded spike (step, population, neuron)"),
    ("~/status", "std_msgs/msg/String", "out, latched", "the job's status as JSON (its JobStatus), at each change"),
    ("~/direction", "std_msgs/msg/String", "in (seqgen)", "ascending, descending or hold"),
    ("~/speed", "std_msgs/msg/Float32", "in (seqgen)", "the wanted dwell per node, in steps"),
    ("~/radius", "std_msgs/msg/Float32", "in (seqgen)", "the wanted radius, relative in [0, 1]"),
    (
        "~/inject",
        "std_msgs/msg/UInt32MultiArray",
        "in (input)",
        "neurons of the input population that fire at the next step",
    ),
    ("~/rate", "std_msgs/msg/Float32", "in (input)", "each input neuron's firing rate in Hz, as a Poisson source"),
];

/// Where the bridge's node is and what it steers.
#[derive(Debug, Clone)]
pub struct Settings {
    /// `ROS_DOMAIN_ID`.
    pub domain: u32,
    /// The node's namespace, `/` or `/a/b`.
    pub namespace: String,
    /// The node's name.
    pub node: String,
    /// The frame the points are in.
    pub frame_id: String,
    /// The spike-source population `~/inject` and `~/rate` drive.
    pub input_population: Option<String>,
    /// The seed of `~/rate`'s Poisson draws.
    pub seed: u64,
}

/// Why the bridge stopped short.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The submission is not a live job.
    #[error("the bridge runs live jobs: the submission has no `live` settings")]
    NotLive,
    /// The input population is not a spike source of the job.
    #[error("--input-population {0:?}: the job has no spike-source population of that name")]
    InputPopulation(String),
    /// `~/rate` needs a paced job, to turn Hz into a probability per step.
    #[error("~/rate needs a paced job (live.tick_us) to turn Hz into spikes per step")]
    Unpaced,
    /// The ROS 2 side failed.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// The service failed or refused.
    #[error(transparent)]
    Service(#[from] ClientError),
}

/// What the bridge passed on, for its report.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Counts {
    /// Spike batches published.
    pub batches: u64,
    /// Polar states published.
    pub polar_states: u64,
    /// Inputs from ROS 2 sent to the job.
    pub inputs: u64,
    /// Messages from ROS 2 that were not inputs (named in the log).
    pub refused: u64,
}

/// How often the job's status is read for `~/status` and for its end.
const STATUS_EVERY: Duration = Duration::from_millis(250);

/// Status reads in a row that may fail (a query lost on the way) before the bridge gives up.
const MAX_FAILED_READS: u32 = 20;

/// Run `submission` (a live job) on `client`'s service as ROS 2 topics until it ends or `stop`
/// is set (then it is cancelled); its last status and what passed.
pub fn run(
    client: &ZenohClient,
    submission: &Submission,
    settings: &Settings,
    stop: &AtomicBool,
) -> Result<(JobStatus, Counts), BridgeError> {
    let live = submission.live.clone().ok_or(BridgeError::NotLive)?;
    let network = &submission.job.network;
    if let Some(name) = &settings.input_population {
        if !network.populations.iter().any(|p| p.name == *name && p.model == Model::SpikeSource) {
            return Err(BridgeError::InputPopulation(name.clone()));
        }
    }
    let names: Vec<String> = network.populations.iter().map(|p| p.name.clone()).collect();
    let mut node = Node::new(client.session(), settings.domain, &settings.namespace, &settings.node)?;
    let polar = node.publisher::<PointStamped>("~/polar", Qos::TOPIC)?;
    let polar_state = node.publisher::<PolarState>("~/polar_state", Qos::TOPIC)?;
    let spike_counts = node.publisher::<UInt32MultiArray>("~/spike_counts", Qos::TOPIC)?;
    let spikes = node.publisher::<SpikeBatch>("~/spikes", Qos::TOPIC)?;
    let status_topic = node.publisher::<StringMessage>("~/status", Qos::LATCHED)?;
    let tick_s = live.tick_us.map(|us| f64::from(us) * 1e-6);
    if settings.input_population.is_some() && tick_s.is_none() {
        return Err(BridgeError::Unpaced);
    }

    let job = client.start_live(submission)?;
    let id = job.id.clone();
    // Inputs go to the job from zenoh's callbacks as they arrive: a robot's command waits for
    // nothing of the bridge's.
    let steer = Steer { to: job.sender(), sent: Arc::default(), refused: Arc::default() };
    let mut subscriptions: Vec<Subscription> = Vec::new();
    if live.seqgen.is_some() {
        subscriptions.extend(seqgen_inputs(&mut node, &steer)?);
    }
    if let (Some(population), Some(tick_s)) = (&settings.input_population, tick_s) {
        subscriptions.extend(population_inputs(&mut node, &steer, population, tick_s, settings.seed)?);
    }
    let header = || Header { stamp: Time::now(), frame_id: settings.frame_id.clone() };
    let mut counts = Counts::default();
    let mut last_status = String::new();
    let mut status_read = Instant::now() - STATUS_EVERY;
    let (mut cancelled, mut failed_reads) = (false, 0);
    loop {
        if stop.load(Ordering::SeqCst) && !cancelled {
            // It may have ended meanwhile: the next status says how it ended, either way.
            let _ = client.cancel(&id);
            cancelled = true;
        }
        // Batches as they come (a millisecond's wait for the first: the pace of a paced job),
        // then the polar states they completed; a bridge that falls behind its job still reads
        // the status when it is due, or `~/status` (and the job's end) would wait for it to
        // catch up.
        let mut wait = Duration::from_millis(1);
        while status_read.elapsed() < STATUS_EVERY {
            let Some(batch) = job.next_batch(wait)? else { break };
            wait = Duration::ZERO;
            let mut per_population = vec![0u32; names.len()];
            for spike in &batch.spikes {
                if let Some(count) = per_population.get_mut(spike.population as usize) {
                    *count += 1;
                }
            }
            spike_counts.publish(&counts_message(&names, &batch, per_population))?;
            spikes.publish(&SpikeBatch {
                header: header(),
                seq: batch.seq,
                step_start: batch.step_start,
                step_end: batch.step_end,
                steps: batch.spikes.iter().map(|s| s.step).collect(),
                populations: batch.spikes.iter().map(|s| s.population).collect(),
                neurons: batch.spikes.iter().map(|s| s.neuron).collect(),
            })?;
            counts.batches += 1;
        }
        while let Some(state) = job.next_polar(Duration::ZERO)? {
            let (x, y) = (state.r * state.phi.cos(), state.r * state.phi.sin());
            polar.publish(&PointStamped { header: header(), point: Point { x, y, z: 0.0 } })?;
            polar_state.publish(&PolarState {
                header: header(),
                step: state.step,
                node: state.node,
                phi: state.phi,
                r: state.r,
            })?;
            counts.polar_states += 1;
        }
        if status_read.elapsed() >= STATUS_EVERY {
            status_read = Instant::now();
            // A query lost on the way is asked again; the job is not given up for it.
            let status = match job.status() {
                Ok(status) => {
                    failed_reads = 0;
                    status
                }
                Err(error) if failed_reads < MAX_FAILED_READS => {
                    failed_reads += 1;
                    eprintln!("s2-ros: reading the job's status: {error}");
                    continue;
                }
                Err(error) => return Err(error.into()),
            };
            let text = codec::to_json(&status);
            if text != last_status {
                status_topic.publish(&StringMessage { data: text.clone() })?;
                last_status = text;
            }
            if status.state.is_terminal() {
                drop(subscriptions);
                counts.inputs = steer.sent.load(Ordering::SeqCst);
                counts.refused = steer.refused.load(Ordering::SeqCst);
                return Ok((status, counts));
            }
        }
    }
}

/// Where the subscriptions' inputs go: straight to the job, counted.
#[derive(Clone)]
struct Steer {
    to: LiveSender,
    sent: Arc<AtomicU64>,
    refused: Arc<AtomicU64>,
}

impl Steer {
    /// Send `input` to the job, or report why a message was not one.
    fn deliver(&self, input: Result<LiveInput, String>) {
        let outcome = input.and_then(|input| self.to.send(None, input).map_err(|e| e.to_string()));
        match outcome {
            Ok(_) => self.sent.fetch_add(1, Ordering::SeqCst),
            Err(refusal) => {
                eprintln!("s2-ros: {refusal}");
                self.refused.fetch_add(1, Ordering::SeqCst)
            }
        };
    }
}

/// A batch's spike counts as `std_msgs/UInt32MultiArray`: one dimension labelled with what each
/// element is, `step_start,step_end,` then the populations' names in network order.
fn counts_message(names: &[String], batch: &s2_proto::SpikeBatch, per_population: Vec<u32>) -> UInt32MultiArray {
    let label = format!("step_start,step_end,{}", names.join(","));
    let size = 2 + per_population.len() as u32;
    let mut data = vec![batch.step_start, batch.step_end];
    data.extend(per_population);
    UInt32MultiArray {
        layout: MultiArrayLayout { dim: vec![MultiArrayDimension { label, size, stride: size }], data_offset: 0 },
        data,
    }
}

/// The sequence generator's controls: `~/direction`, `~/speed`, `~/radius`.
fn seqgen_inputs(node: &mut Node, steer: &Steer) -> Result<Vec<Subscription>, NodeError> {
    let control = |control: SeqGenControl| Ok(LiveInput::SeqGen(control));
    let to = steer.clone();
    let direction = node.subscription::<StringMessage>("~/direction", Qos::TOPIC, move |message| {
        let direction = match message.data.trim() {
            "ascending" => Ok(SeqGenDirection::Ascending),
            "descending" => Ok(SeqGenDirection::Descending),
            "hold" => Ok(SeqGenDirection::Hold),
            other => Err(format!("~/direction {other:?}: ascending, descending or hold")),
        };
        to.deliver(direction.and_then(|d| control(SeqGenControl { direction: Some(d), ..Default::default() })));
    })?;
    let to = steer.clone();
    let speed = node.subscription::<Float32>("~/speed", Qos::TOPIC, move |message| {
        let dwell = f64::from(message.data);
        let input = if dwell.is_finite() && dwell > 0.0 {
            control(SeqGenControl { speed: Some(Speed::DwellSteps(dwell)), ..Default::default() })
        } else {
            Err(format!("~/speed {dwell}: a dwell per node, in steps, above 0"))
        };
        to.deliver(input);
    })?;
    let to = steer.clone();
    let radius = node.subscription::<Float32>("~/radius", Qos::TOPIC, move |message| {
        let r = f64::from(message.data);
        let input = if (0.0..=1.0).contains(&r) {
            control(SeqGenControl { radius: Some(Radius::Relative(r.into())), ..Default::default() })
        } else {
            Err(format!("~/radius {r}: relative, in [0, 1]"))
        };
        to.deliver(input);
    })?;
    Ok(vec![direction, speed, radius])
}

/// An input population's controls: `~/inject` and `~/rate` (Hz, turned into a probability per
/// tick of `tick_s`).
fn population_inputs(
    node: &mut Node,
    steer: &Steer,
    population: &str,
    tick_s: f64,
    seed: u64,
) -> Result<Vec<Subscription>, NodeError> {
    let (to, name) = (steer.clone(), population.to_string());
    let inject = node.subscription::<UInt32MultiArray>("~/inject", Qos::TOPIC, move |message| {
        to.deliver(Ok(LiveInput::Inject(Inject { population: name.clone(), neurons: message.data })));
    })?;
    let (to, name) = (steer.clone(), population.to_string());
    let rate = node.subscription::<Float32>("~/rate", Qos::TOPIC, move |message| {
        let p = f64::from(message.data) * tick_s;
        let input = if (0.0..=1.0).contains(&p) {
            Ok(LiveInput::Poisson { population: name.clone(), p, seed })
        } else {
            Err(format!("~/rate {} Hz: a rate from 0 to one spike per tick ({} Hz)", message.data, 1.0 / tick_s))
        };
        to.deliver(input);
    })?;
    Ok(vec![inject, rate])
}
