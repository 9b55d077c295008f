//! Live jobs inside a service: the link between a running live job and its owner (inputs in,
//! lease, counters), and the observer that applies inputs before each step, paces the ticks,
//! and decodes the sequence generator's polar state after each batch.

use crate::runner::Progress;
use s2_board::host::{HostError, LiveEvent, LiveReceiver, LiveWaker};
use s2_board::protocol::PeSpikes;
use s2_board::transceiver::{BoardError, Transceiver};
use s2_proto::live::{check, Applied, EngineInput, Live, LiveCounters, LiveInput, LiveMessage};
use s2_proto::{Job, Limits, SpikeBatch};
use s2_engine::seqgen::{LiveControl, PolarDecoder};
use s2_engine::{Engine, Observer};
use std::collections::VecDeque;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Inputs most a link holds before it drops new ones (a robot publishing faster than the job
/// runs).
const MAX_PENDING: usize = 4096;

/// What a running live job shares with the APIs that feed it.
#[derive(Debug)]
pub struct LiveLink {
    pub owner: String,
    lease: Duration,
    state: Mutex<LinkState>,
    /// Told of each input (the board's host loop, which waits on the chip's output otherwise).
    waker: Mutex<Option<LiveWaker>>,
}

#[derive(Debug)]
struct LinkState {
    pending: VecDeque<LiveMessage>,
    counters: LiveCounters,
    /// The next sequence number expected from the owner.
    next_seq: u64,
    /// Whether the owner's lease liveliness token is present.
    token: bool,
    /// Whether the owner has sent anything yet.
    heard: bool,
    last_sign: Instant,
}

/// Why a live run stopped before its step cap.
#[derive(Debug, Clone, PartialEq)]
pub enum Stop {
    Cancelled,
    LeaseExpired(Duration),
    TimeCap(Duration),
}

impl LiveLink {
    pub fn new(owner: &str, live: &Live) -> LiveLink {
        LiveLink {
            owner: owner.into(),
            lease: Duration::from_millis(live.lease_ms.max(1) as u64),
            state: Mutex::new(LinkState {
                pending: VecDeque::new(),
                counters: LiveCounters::default(),
                next_seq: 0,
                token: false,
                heard: false,
                last_sign: Instant::now(),
            }),
            waker: Mutex::new(None),
        }
    }

    /// A message from the owner: queued for the next step, and a sign of life.
    pub fn push(&self, message: LiveMessage) {
        let mut state = self.state.lock().unwrap();
        state.last_sign = Instant::now();
        state.heard = true;
        if message.seq > state.next_seq {
            state.counters.input_gaps += message.seq - state.next_seq;
        }
        state.next_seq = state.next_seq.max(message.seq + 1);
        if matches!(message.input, LiveInput::KeepAlive) {
            return;
        }
        if state.pending.len() >= MAX_PENDING {
            state.counters.inputs_dropped += 1;
            return;
        }
        state.pending.push_back(message);
        drop(state);
        if let Some(waker) = &*self.waker.lock().unwrap() {
            waker.wake();
        }
    }

    /// Who is told of each input from now on (`None`: nobody).
    pub fn set_waker(&self, waker: Option<LiveWaker>) {
        *self.waker.lock().unwrap() = waker;
    }

    /// The owner's lease token appeared or went away.
    pub fn token(&self, present: bool) {
        let mut state = self.state.lock().unwrap();
        state.token = present;
        state.last_sign = Instant::now();
    }

    /// Wait, at most the lease, for the owner to be there — its lease token, or a message — so
    /// that a live run starts with its robot listening rather than publish to nobody; false if
    /// it never came.
    pub fn await_owner(&self) -> bool {
        let deadline = Instant::now() + self.lease;
        loop {
            let state = self.state.lock().unwrap();
            if state.token || state.heard {
                return true;
            }
            drop(state);
            if Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// `None` while the owner holds the lease (its token is present, or it showed a sign of
    /// life within the lease); otherwise how long it has been silent.
    fn silent_for(&self) -> Option<Duration> {
        let state = self.state.lock().unwrap();
        let silent = state.last_sign.elapsed();
        (!state.token && silent > self.lease).then_some(silent)
    }

    pub fn counters(&self) -> LiveCounters {
        self.state.lock().unwrap().counters.clone()
    }

    fn take(&self) -> VecDeque<LiveMessage> {
        std::mem::take(&mut self.state.lock().unwrap().pending)
    }

    pub fn count(&self, update: impl FnOnce(&mut LiveCounters)) {
        update(&mut self.state.lock().unwrap().counters);
    }
}

/// Drives a live run: an [`Observer`] of `s2_engine::run_with`.
pub struct LiveRun<'a> {
    job: &'a Job,
    link: &'a LiveLink,
    progress: &'a mut dyn Progress,
    control: Option<LiveControl>,
    decoder: Option<PolarDecoder>,
    tick: Option<Duration>,
    started: Instant,
    cap: Option<Duration>,
    pub stop: Option<Stop>,
}

impl<'a> LiveRun<'a> {
    /// `control`: the sequence generator's, when the job states its design; `cap`: the admin's
    /// limit on a live job's wall time.
    pub fn new(
        job: &'a Job,
        live: &Live,
        link: &'a LiveLink,
        progress: &'a mut dyn Progress,
        control: Option<LiveControl>,
        cap: Option<Duration>,
    ) -> LiveRun<'a> {
        let decoder = control.as_ref().map(|c| c.decoder(job));
        LiveRun {
            job,
            link,
            progress,
            control,
            decoder,
            tick: live.tick_us.map(|us| Duration::from_micros(us as u64)),
            started: Instant::now(),
            cap,
            stop: None,
        }
    }

    /// Wait for this step's tick; count it late when it starts more than a tick after its time.
    fn pace(&mut self, step: u32) {
        let Some(tick) = self.tick else { return };
        let due = self.started + tick * step;
        let now = Instant::now();
        if now < due {
            std::thread::sleep(due - now);
        } else if now - due > tick {
            self.link.count(|c| c.late_ticks += 1);
        }
    }
}

impl Observer for LiveRun<'_> {
    fn before_step(&mut self, step: u32, engine: &mut dyn Engine) {
        self.pace(step);
        for message in self.link.take() {
            let at = message.step.unwrap_or(step);
            let Some(inputs) = engine_inputs(self.control.as_mut(), at, message.input) else {
                self.link.count(|c| c.inputs_dropped += 1);
                continue;
            };
            for input in inputs {
                let applied = Applied { step: at, input };
                let outcome = check(&self.job.network, &applied, &Limits::default())
                    .map_err(|e| e.to_string())
                    .and_then(|()| engine.apply(&applied).map_err(|e| e.to_string()));
                match outcome {
                    Ok(()) => self.link.count(|c| c.inputs_applied += 1),
                    Err(error) => {
                        tracing::debug!(%error, "live input dropped");
                        self.link.count(|c| c.inputs_dropped += 1);
                    }
                }
            }
        }
    }

    fn on_batch(&mut self, batch: &SpikeBatch) {
        self.progress.batch(batch);
        if let Some(state) = self.decoder.as_mut().and_then(|d| d.observe(batch)) {
            self.progress.polar(&state);
        }
        self.link.count(|c| c.step = batch.step_end);
    }

    fn keep_going(&mut self) -> bool {
        self.stop = stop_reason(self.progress, self.link, self.started, self.cap);
        self.stop.is_none()
    }
}

/// The engine inputs of a message's input for `step` (sequence-generator control through
/// `control`'s tuning curves); `None` for control of a job that states no design.
fn engine_inputs(control: Option<&mut LiveControl>, step: u32, input: LiveInput) -> Option<Vec<EngineInput>> {
    match input {
        LiveInput::SeqGen(seqgen) => control.map(|c| c.translate(step, &seqgen)),
        raw => Some(raw.into_engine_input().into_iter().collect()),
    }
}

/// Whether a live run started at `started` must stop now, and why.
pub fn stop_reason(progress: &dyn Progress, link: &LiveLink, started: Instant, cap: Option<Duration>) -> Option<Stop> {
    if progress.cancelled() {
        Some(Stop::Cancelled)
    } else if let Some(silent) = link.silent_for() {
        Some(Stop::LeaseExpired(silent))
    } else {
        cap.filter(|cap| started.elapsed() > *cap).map(Stop::TimeCap)
    }
}

/// Ticks beyond the last streamed one that the host grants the chip, having sent everything due
/// up to there (the spikes of replaced generators): the chip waits at the grant rather than run
/// ahead of its inputs. A generator update "for the next step" lands just beyond the grant.
const GRANT_LEAD: u32 = 3;

/// How long the board's host loop waits for a tick or an input before it looks for a stop.
const QUIET: Duration = Duration::from_millis(10);

/// How long the host waits, once the chip is done, for the output of its last ticks.
const LAST_OUTPUT: Duration = Duration::from_millis(100);

/// A live run on the board: the chip runs paced; inputs become injections and silences sent
/// ahead of its ticks; each tick's spikes stream back into batches and polar states. The result
/// is read from DRAM afterwards, so a lost live datagram costs a late batch, not a wrong result.
pub struct BoardLive<'a> {
    pub job: &'a Job,
    pub mapping: &'a s2_board::mapper::Mapping,
    pub link: &'a LiveLink,
    pub control: Option<LiveControl>,
    pub cap: Option<Duration>,
}

/// A replaced source population: the host's own generator for it and the next step it produces.
struct HostSource {
    generator: s2_engine::SourceGenerator,
    next: u32,
}

/// The PEs of one population: (routing key, first neuron, end).
type PopulationPes = Vec<(u32, u32, u32)>;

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

impl BoardLive<'_> {
    /// Run until the last tick, a stop, or a fault. `stop` is asked between ticks.
    pub fn run(
        &mut self,
        board: &mut Transceiver,
        tick: Duration,
        progress: &mut dyn Progress,
        stop: &mut dyn FnMut(&mut dyn Progress) -> Option<Stop>,
    ) -> Result<Option<Stop>, HostError> {
        let mut receiver = LiveReceiver::register(board)?;
        // Each input wakes the loop at once: one for the next tick must reach the chip before
        // that tick starts, not after the chip's next output.
        self.link.set_waker(Some(receiver.waker()?));
        let outcome = self.serve(board, &mut receiver, tick, progress, stop);
        self.link.set_waker(None);
        outcome
    }

    fn serve(
        &mut self,
        board: &mut Transceiver,
        receiver: &mut LiveReceiver,
        tick: Duration,
        progress: &mut dyn Progress,
        stop: &mut dyn FnMut(&mut dyn Progress) -> Option<Stop>,
    ) -> Result<Option<Stop>, HostError> {
        let job = self.job;
        let steps = self.mapping.steps;
        let mut decoder = self.control.as_ref().map(|c| c.decoder(job));
        let mut sources: std::collections::HashMap<usize, HostSource> = std::collections::HashMap::new();
        let batch_steps = job.run.batch_steps.max(1);
        let recorded: Vec<bool> = job.network.populations.iter().map(|p| p.record.spikes).collect();
        let owner_of: std::collections::HashMap<u32, (u32, u32)> = self
            .mapping
            .slices
            .iter()
            .zip(&self.mapping.images)
            .map(|(s, image)| (image.routing_key, (s.population as u32, s.start)))
            .collect();
        let mut pes: Vec<PopulationPes> = vec![Vec::new(); job.network.populations.len()];
        for (s, image) in self.mapping.slices.iter().zip(&self.mapping.images) {
            pes[s.population].push((image.routing_key, s.start, s.end));
        }
        let mut batch = SpikeBatch { seq: 0, step_start: 0, step_end: 0, spikes: Vec::new() };
        let (mut next_tick, mut last_status, mut finished) = (0u32, Instant::now(), None);
        let mut granted = GRANT_LEAD;
        board.grant(granted)?;
        let mut running = false;
        loop {
            // Inputs, each for its step or, without one, as soon as it can land: an injection
            // on the first tick the chip has not started, a generator update on the first tick
            // not granted (the spikes of the generators it replaces are sent up to the grant).
            for message in self.link.take() {
                let asap = message.step.is_none();
                let at = message.step.unwrap_or(granted + 1);
                let Some(inputs) = engine_inputs(self.control.as_mut(), at, message.input) else {
                    self.link.count(|c| c.inputs_dropped += 1);
                    continue;
                };
                for input in inputs {
                    let applied = Applied { step: at, input };
                    let valid = check(&job.network, &applied, &Limits::default()).is_ok();
                    let p = job.population_index(applied.input.population());
                    let taken = match (valid, p, &applied.input) {
                        (true, Some(p), EngineInput::Inject { neurons, .. }) => {
                            inject(board, &pes[p], (!asap).then_some(at), granted + 1, neurons)?
                        }
                        (true, Some(p), EngineInput::SetGenerators { generators, .. }) => {
                            // Spikes already sent for steps at or after `at` cannot be taken back.
                            let sent_up_to = sources.get(&p).map_or(0, |source| source.next);
                            let keys: Vec<u32> = pes[p].iter().map(|&(key, ..)| key).collect();
                            let silenced = at >= sent_up_to && at > next_tick && landed(board.silence(at, &keys))?;
                            if silenced {
                                let size = job.network.populations[p].size;
                                let source = sources.entry(p).or_insert_with(|| HostSource {
                                    generator: s2_engine::SourceGenerator::new(size),
                                    next: at,
                                });
                                source.generator.set_generators(at, generators);
                            }
                            silenced
                        }
                        _ => false,
                    };
                    self.link.count(|c| if taken { c.inputs_applied += 1 } else { c.inputs_dropped += 1 });
                }
            }
            // The replaced generators' spikes up to the next grant, then the grant.
            let grant = (next_tick + GRANT_LEAD).min(steps);
            for (&p, source) in &mut sources {
                while source.next <= grant && source.next < steps {
                    let neurons = source.generator.fire(source.next);
                    if !neurons.is_empty() && !inject(board, &pes[p], Some(source.next), granted + 1, &neurons)? {
                        self.link.count(|c| c.outputs_dropped += 1);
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
            if let Some(stopped) = stop(progress) {
                board.stop()?;
                return Ok(Some(stopped));
            }
            if next_tick >= steps || finished.is_some() || last_status.elapsed() > Duration::from_millis(100) {
                last_status = Instant::now();
                let status = board.status()?;
                self.link.count(|c| c.late_ticks = status.deadline_misses as u64);
                match status.state {
                    s2_board::protocol::RunState::Running => {}
                    s2_board::protocol::RunState::Done if status.ticks == steps => {
                        // The chip is done; the output of its last ticks may still be on its way.
                        let since = *finished.get_or_insert_with(Instant::now);
                        if next_tick >= steps {
                            return Ok(None);
                        }
                        if since.elapsed() > LAST_OUTPUT {
                            self.link.count(|c| c.outputs_dropped += (steps - next_tick) as u64);
                            return Ok(None);
                        }
                    }
                    s2_board::protocol::RunState::Failed => return Err(HostError::RunFailed(status.error)),
                    _ => return Err(HostError::Incomplete { ticks: status.ticks, steps }),
                }
            }
            // Outputs: a streamed tick into the batch; a tick never seen is an output lost.
            if let LiveEvent::Tick(at, spikes) = receiver.next(QUIET)? {
                if at >= next_tick {
                    if at > next_tick {
                        self.link.count(|c| c.outputs_dropped += (at - next_tick) as u64);
                    }
                    let mut events: Vec<s2_proto::SpikeEvent> = spikes
                        .iter()
                        .filter_map(|(key, neurons)| owner_of.get(key).map(|&(p, start)| (p, start, neurons)))
                        .filter(|(p, ..)| recorded[*p as usize])
                        .flat_map(|(p, start, neurons)| {
                            neurons.iter().map(move |&n| s2_proto::SpikeEvent {
                                step: at,
                                population: p,
                                neuron: start + n as u32,
                            })
                        })
                        .collect();
                    events.sort_by_key(|e| (e.population, e.neuron));
                    batch.spikes.extend(events);
                    next_tick = at + 1;
                    if next_tick % batch_steps == 0 || next_tick == steps {
                        batch.step_end = next_tick;
                        let next = SpikeBatch {
                            seq: batch.seq + 1,
                            step_start: next_tick,
                            step_end: next_tick,
                            spikes: Vec::new(),
                        };
                        let done = std::mem::replace(&mut batch, next);
                        progress.batch(&done);
                        if let Some(state) = decoder.as_mut().and_then(|d| d.observe(&done)) {
                            progress.polar(&state);
                        }
                        self.link.count(|c| c.step = next_tick);
                    }
                }
            }
        }
    }
}
