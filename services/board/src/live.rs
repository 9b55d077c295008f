//! The host side of a live run on the chip: inputs become injections and source silences sent
//! ahead of the chip's ticks (split over the PEs of their population, by routing key), a grant
//! keeps the chip behind the inputs the host has sent, and each tick's streamed spikes become
//! spike batches. Whoever steers the job (a service's live link) is behind [`LiveSteering`].
//! The result is read from DRAM afterwards ([`crate::host::read`]), so a lost live datagram
//! costs a late batch, not a wrong result.

use crate::host::{HostError, LiveEvent, LiveReceiver};
use crate::mapper::Mapping;
use crate::protocol::{PeSpikes, RunState};
use crate::transceiver::{BoardError, Transceiver};
use s2_engine::SourceGenerator;
use s2_proto::live::{check, Applied, EngineInput, Inject, SetGenerators};
use s2_proto::{Batcher, Job, Limits, SpikeBatch, SpikeEvent};
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// Ticks beyond the last streamed one that the host grants the chip, having sent everything due
/// up to there (the spikes of replaced generators): the chip waits at the grant rather than run
/// ahead of its inputs. A generator update "for the next step" lands just beyond the grant.
const GRANT_LEAD: u32 = 3;

/// How long the host loop waits for a tick or an input before it looks for a stop.
const QUIET: Duration = Duration::from_millis(10);

/// How long the host waits, once the chip is done, for the output of its last ticks.
const LAST_OUTPUT: Duration = Duration::from_millis(100);

/// An engine-level input for the chip: for its step, or as soon as it can land.
#[derive(Debug, Clone, PartialEq)]
pub struct TimedInput {
    /// The input and the step it is for (for an as-soon-as-possible input, the step the steering
    /// was told a generator update would land on).
    pub applied: Applied,
    /// Stated without a step: an injection then lands on the first tick the chip has not started.
    pub asap: bool,
}

/// What a live run on the chip counts for its owner.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LiveCount {
    /// An input reached the chip in time.
    Applied,
    /// An input was invalid or came too late.
    Dropped,
    /// Ticks whose output never streamed back, or replaced-generator spikes the chip refused.
    OutputsDropped(u64),
    /// Ticks the chip ran late so far (held at its grant or behind its clock).
    LateTicks(u64),
}

/// Whoever steers a live run on the chip.
pub trait LiveSteering {
    /// The inputs that arrived since the last call; one without a step is taken to be for
    /// `next_free`, the first tick a generator update can still land on.
    fn inputs(&mut self, next_free: u32) -> Vec<TimedInput>;
    /// A count for the owner.
    fn count(&mut self, what: LiveCount);
    /// A completed batch of the chip's streamed output.
    fn batch(&mut self, batch: &SpikeBatch);
    /// Asked between ticks: whether the run must stop now.
    fn should_stop(&mut self) -> bool;
}

/// How a live run on the chip ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LiveEnd {
    /// Every step ran.
    Finished,
    /// [`LiveSteering::should_stop`] said so; the chip was stopped.
    Stopped,
}

/// A replaced source population: the host's own generator for it and the next step it produces.
struct HostSource {
    generator: SourceGenerator,
    next: u32,
}

/// The PEs of one population: (routing key, first neuron, end).
type PopulationPes = Vec<(u32, u32, u32)>;

/// Run the loaded `mapping` of `job` live, paced at `tick`, until its last tick, a stop, or a
/// fault.
pub fn run_live(
    board: &mut Transceiver,
    job: &Job,
    mapping: &Mapping,
    tick: Duration,
    steering: &mut dyn LiveSteering,
    on_waker: &mut dyn FnMut(Option<crate::host::LiveWaker>),
) -> Result<LiveEnd, HostError> {
    let mut receiver = LiveReceiver::register(board)?;
    // Each input wakes the loop at once: one for the next tick must reach the chip before that
    // tick starts, not after the chip's next output.
    on_waker(Some(receiver.waker()?));
    let outcome = ChipLive::new(job, mapping).serve(board, &mut receiver, tick, steering);
    on_waker(None);
    outcome
}

/// What the host loop keeps while the chip runs.
struct ChipLive<'a> {
    job: &'a Job,
    steps: u32,
    /// Each PE's routing key → its population and first neuron.
    owner_of: HashMap<u32, (u32, u32)>,
    pes: Vec<PopulationPes>,
    recorded: Vec<bool>,
    sources: HashMap<usize, HostSource>,
}

impl<'a> ChipLive<'a> {
    fn new(job: &'a Job, mapping: &Mapping) -> ChipLive<'a> {
        let owner_of = mapping
            .slices
            .iter()
            .zip(&mapping.images)
            .map(|(s, image)| (image.routing_key, (s.population as u32, s.start)))
            .collect();
        let mut pes: Vec<PopulationPes> = vec![Vec::new(); job.network.populations.len()];
        for (s, image) in mapping.slices.iter().zip(&mapping.images) {
            pes[s.population].push((image.routing_key, s.start, s.end));
        }
        ChipLive {
            job,
            steps: mapping.steps,
            owner_of,
            pes,
            recorded: job.network.populations.iter().map(|p| p.record.spikes).collect(),
            sources: HashMap::new(),
        }
    }

    fn serve(
        &mut self,
        board: &mut Transceiver,
        receiver: &mut LiveReceiver,
        tick: Duration,
        steering: &mut dyn LiveSteering,
    ) -> Result<LiveEnd, HostError> {
        let steps = self.steps;
        let mut batcher = Batcher::new(self.job.run.batch_steps, steps);
        let (mut next_tick, mut last_status, mut finished) = (0u32, Instant::now(), None);
        let mut granted = GRANT_LEAD;
        board.grant(granted)?;
        let mut running = false;
        loop {
            // Inputs, each for its step or, without one, as soon as it can land: an injection
            // on the first tick the chip has not started, a generator update on the first tick
            // not granted (the spikes of the generators it replaces are sent up to the grant).
            for input in steering.inputs(granted + 1) {
                let taken = self.apply(board, &input, next_tick, granted)?;
                steering.count(if taken { LiveCount::Applied } else { LiveCount::Dropped });
            }
            // The replaced generators' spikes up to the next grant, then the grant.
            let grant = (next_tick + GRANT_LEAD).min(steps);
            for (&p, source) in &mut self.sources {
                while source.next <= grant && source.next < steps {
                    let neurons = source.generator.fire(source.next);
                    if !neurons.is_empty() && !inject(board, &self.pes[p], Some(source.next), granted + 1, &neurons)? {
                        steering.count(LiveCount::OutputsDropped(1));
                    }
                    source.next += 1;
                }
            }
            if grant > granted {
                granted = grant;
                board.grant(granted)?;
            }
            // The chip starts once the inputs sent before it (while the job was queued) are in.
            if !running {
                board.start(Some(tick))?;
                running = true;
            }
            if steering.should_stop() {
                board.stop()?;
                return Ok(LiveEnd::Stopped);
            }
            if next_tick >= steps || finished.is_some() || last_status.elapsed() > Duration::from_millis(100) {
                last_status = Instant::now();
                let status = board.status()?;
                steering.count(LiveCount::LateTicks(status.deadline_misses as u64));
                match status.state {
                    RunState::Running => {}
                    RunState::Done if status.ticks == steps => {
                        // The chip is done; the output of its last ticks may still be on its way.
                        let since = *finished.get_or_insert_with(Instant::now);
                        if next_tick >= steps {
                            return Ok(LiveEnd::Finished);
                        }
                        if since.elapsed() > LAST_OUTPUT {
                            steering.count(LiveCount::OutputsDropped((steps - next_tick) as u64));
                            return Ok(LiveEnd::Finished);
                        }
                    }
                    RunState::Failed => return Err(HostError::RunFailed(status.error)),
                    _ => return Err(HostError::Incomplete { ticks: status.ticks, steps }),
                }
            }
            // Outputs: a streamed tick into the batch; a tick never seen is an output lost.
            if let LiveEvent::Tick(at, spikes) = receiver.next(QUIET)? {
                if at >= next_tick {
                    if at > next_tick {
                        steering.count(LiveCount::OutputsDropped((at - next_tick) as u64));
                    }
                    // Ticks lost on the way close their batches without their spikes (DRAM has
                    // them: the result is read from there).
                    for step in next_tick..at {
                        if let Some(batch) = batcher.end_step(step) {
                            steering.batch(&batch);
                        }
                    }
                    self.tick_spikes(at, &spikes, batcher.spikes());
                    if let Some(batch) = batcher.end_step(at) {
                        steering.batch(&batch);
                    }
                    next_tick = at + 1;
                }
            }
        }
    }

    /// Send one input to the chip; false if it was invalid or came too late.
    fn apply(
        &mut self,
        board: &mut Transceiver,
        input: &TimedInput,
        next_tick: u32,
        granted: u32,
    ) -> Result<bool, BoardError> {
        let job = self.job;
        let applied = &input.applied;
        let at = applied.step;
        if check(&job.network, applied, &Limits::default()).is_err() {
            return Ok(false);
        }
        let Some(p) = job.population_index(applied.input.population()) else { return Ok(false) };
        match &applied.input {
            EngineInput::Inject(Inject { neurons, .. }) => {
                inject(board, &self.pes[p], (!input.asap).then_some(at), granted + 1, neurons)
            }
            EngineInput::SetGenerators(SetGenerators { generators, .. }) => {
                // Spikes already sent for steps at or after `at` cannot be taken back.
                let sent_up_to = self.sources.get(&p).map_or(0, |source| source.next);
                let keys: Vec<u32> = self.pes[p].iter().map(|&(key, ..)| key).collect();
                let silenced = at >= sent_up_to && at > next_tick && landed(board.silence(at, &keys))?;
                if silenced {
                    let size = job.network.populations[p].size;
                    let source = self
                        .sources
                        .entry(p)
                        .or_insert_with(|| HostSource { generator: SourceGenerator::new(size), next: at });
                    source.generator.set_generators(at, generators);
                }
                Ok(silenced)
            }
        }
    }

    /// A streamed tick's recorded spikes, in (population, neuron) order, onto `out`.
    fn tick_spikes(&self, at: u32, spikes: &PeSpikes, out: &mut Vec<SpikeEvent>) {
        let mut events: Vec<SpikeEvent> = spikes
            .iter()
            .filter_map(|(key, neurons)| self.owner_of.get(key).map(|&(p, start)| (p, start, neurons)))
            .filter(|(p, ..)| self.recorded[*p as usize])
            .flat_map(|(p, start, neurons)| {
                neurons.iter().map(move |&n| SpikeEvent { step: at, population: p, neuron: start + n as u32 })
            })
            .collect();
        events.sort_by_key(|e| (e.population, e.neuron));
        out.extend(events);
    }
}

/// Inject `neurons` of a population, split over its PEs, at `tick`, or with `None` at the first
/// tick the chip has not started — at `ungranted`, a tick the chip cannot reach before it all
/// arrives, when it takes more than one datagram and so could not land whole. False if the board
/// refused it as late.
fn inject(
    board: &mut Transceiver,
    pes: &PopulationPes,
    tick: Option<u32>,
    ungranted: u32,
    neurons: &[u32],
) -> Result<bool, BoardError> {
    let spikes: PeSpikes = pes
        .iter()
        .map(|&(key, start, end)| {
            (key, neurons.iter().filter(|n| (start..end).contains(n)).map(|n| (n - start) as u8).collect::<Vec<u8>>())
        })
        .filter(|(_, local)| !local.is_empty())
        .collect();
    if spikes.is_empty() {
        return Ok(true);
    }
    let tick = tick.or((!Transceiver::fits_one_datagram(&spikes)).then_some(ungranted));
    landed(board.inject(tick, &spikes))
}

/// Whether a live input reached the board in time: false if it refused it as late.
fn landed<T>(outcome: Result<T, BoardError>) -> Result<bool, BoardError> {
    match outcome {
        Ok(_) => Ok(true),
        Err(BoardError::Refused { .. }) => Ok(false),
        Err(e) => Err(e),
    }
}
