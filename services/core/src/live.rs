//! Live jobs inside a service: the link between a live job and its owner (inputs in, lease,
//! counters), and the CPU twin's observer that applies inputs before each step, paces the
//! ticks, and decodes the sequence generator's polar state after each batch. (The board's
//! host loop is `s2_board::live`; `runner/board.rs` adapts the link to it.)

use crate::progress::Progress;
use s2_board::host::LiveWaker;
use s2_board::live::TimedInput;
use s2_engine::seqgen::{LiveControl, PolarDecoder};
use s2_engine::{Engine, Observer};
use s2_proto::live::{check, Applied, EngineInput, Live, LiveCounters, LiveInput, LiveMessage};
use s2_proto::{Job, Limits, SpikeBatch};
use std::collections::VecDeque;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Inputs most a link holds before it drops new ones (a robot publishing faster than the job
/// runs).
const MAX_PENDING: usize = 4096;

/// What a running live job shares with the APIs that feed it.
#[derive(Debug)]
pub struct LiveLink {
    /// User who owns the live job.
    pub owner: String,
    /// How long the owner may be silent: every message of the owner's (its token authenticates
    /// it) renews the lease; nothing else does.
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
    /// Whether the owner has sent anything yet.
    heard: bool,
    last_sign: Instant,
}

/// Why a live run stopped before its step cap.
#[derive(Debug, Clone, PartialEq)]
pub enum Stop {
    /// The job was cancelled.
    Cancelled,
    /// The owner showed no sign of life for longer than the lease; holds how long it had been silent.
    LeaseExpired(Duration),
    /// The run passed the service's cap on a live job's wall time; holds the cap.
    TimeCap(Duration),
}

impl LiveLink {
    /// A link for `owner`'s live job with `live`'s lease (at least 1 ms) and no inputs yet.
    pub fn new(owner: &str, live: &Live) -> LiveLink {
        LiveLink {
            owner: owner.into(),
            lease: Duration::from_millis(live.lease_ms.max(1) as u64),
            state: Mutex::new(LinkState {
                pending: VecDeque::new(),
                counters: LiveCounters::default(),
                next_seq: 0,
                heard: false,
                last_sign: Instant::now(),
            }),
            waker: Mutex::new(None),
        }
    }

    /// A message for the job, queued for the next step; from its owner (`from_owner`), also a
    /// sign of life that renews the lease (an admin may steer a job, but not hold it).
    pub fn push(&self, message: LiveMessage, from_owner: bool) {
        let mut state = self.state.lock().unwrap();
        if from_owner {
            state.last_sign = Instant::now();
            state.heard = true;
        }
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

    /// Wait, at most the lease, for the owner to be there — a message of its own, sent once it
    /// listens — so that a live run starts with its robot listening rather than publish to
    /// nobody; false if it never came. The lease is counted from the start.
    pub fn await_owner(&self) -> bool {
        let deadline = Instant::now() + self.lease;
        loop {
            let mut state = self.state.lock().unwrap();
            if state.heard {
                state.last_sign = Instant::now();
                return true;
            }
            drop(state);
            if Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// `None` while the owner holds the lease (it showed a sign of life within the lease);
    /// otherwise how long it has been silent.
    fn silent_for(&self) -> Option<Duration> {
        let silent = self.state.lock().unwrap().last_sign.elapsed();
        (silent > self.lease).then_some(silent)
    }

    /// A copy of the job's live counters now.
    pub fn counters(&self) -> LiveCounters {
        self.state.lock().unwrap().counters.clone()
    }

    /// The inputs queued since the last call.
    pub(crate) fn take(&self) -> VecDeque<LiveMessage> {
        std::mem::take(&mut self.state.lock().unwrap().pending)
    }

    /// Update the job's live counters with `update`.
    pub fn count(&self, update: impl FnOnce(&mut LiveCounters)) {
        update(&mut self.state.lock().unwrap().counters);
    }
}

/// What both runners' live loops keep for the owner: the link, the sequence generator's control
/// and decoder, the progress, and when and why the run must stop.
pub struct LiveSession<'a> {
    /// The job's link to its owner.
    pub link: &'a LiveLink,
    /// Where batches and polar states go.
    pub progress: &'a mut dyn Progress,
    control: Option<LiveControl>,
    decoder: Option<PolarDecoder>,
    started: Instant,
    cap: Option<Duration>,
    /// Why the run stopped early, once it has.
    pub stop: Option<Stop>,
}

impl<'a> LiveSession<'a> {
    /// `control`: the sequence generator's, when the job states its design; `cap`: the admin's
    /// limit on a live job's wall time, counted from now.
    pub fn new(
        job: &Job,
        link: &'a LiveLink,
        progress: &'a mut dyn Progress,
        control: Option<LiveControl>,
        cap: Option<Duration>,
    ) -> LiveSession<'a> {
        let decoder = control.as_ref().map(|c| c.decoder(job));
        LiveSession { link, progress, control, decoder, started: Instant::now(), cap, stop: None }
    }

    /// The owner's inputs since the last call as engine inputs, each for its step or, without
    /// one, for `default_step`; control of a job that states no design is counted dropped.
    pub fn inputs(&mut self, default_step: u32) -> Vec<TimedInput> {
        let mut inputs = Vec::new();
        for message in self.link.take() {
            let asap = message.step.is_none();
            let step = message.step.unwrap_or(default_step);
            match engine_inputs(self.control.as_mut(), step, message.input) {
                Some(engine) => {
                    inputs
                        .extend(engine.into_iter().map(|input| TimedInput { applied: Applied { step, input }, asap }));
                }
                None => self.link.count(|c| c.inputs_dropped += 1),
            }
        }
        inputs
    }

    /// A batch is complete: to the progress, with the polar state it completes.
    pub fn output(&mut self, batch: &SpikeBatch) {
        self.progress.batch(batch);
        if let Some(state) = self.decoder.as_mut().and_then(|d| d.observe(batch)) {
            self.progress.polar(&state);
        }
        self.link.count(|c| c.step = batch.step_end);
    }

    /// Whether the run must stop now (cancelled, lease gone, time cap), noting why.
    pub fn should_stop(&mut self) -> bool {
        self.stop = stop_reason(self.progress, self.link, self.started, self.cap);
        self.stop.is_some()
    }
}

/// Drives a live run on the CPU twin: an [`Observer`] of `s2_engine::run_with`.
pub struct LiveRun<'a> {
    job: &'a Job,
    /// The owner's side of the run.
    pub session: LiveSession<'a>,
    tick: Option<Duration>,
    started: Instant,
}

impl<'a> LiveRun<'a> {
    /// A run of `job` paced at `live`'s tick.
    pub fn new(job: &'a Job, live: &Live, session: LiveSession<'a>) -> LiveRun<'a> {
        LiveRun { job, session, tick: live.tick_us.map(|us| Duration::from_micros(us as u64)), started: Instant::now() }
    }

    /// Wait for this step's tick; count it late when it starts more than a tick after its time.
    fn pace(&mut self, step: u32) {
        let Some(tick) = self.tick else { return };
        let due = self.started + tick * step;
        let now = Instant::now();
        if now < due {
            std::thread::sleep(due - now);
        } else if now - due > tick {
            self.session.link.count(|c| c.late_ticks += 1);
        }
    }
}

impl Observer for LiveRun<'_> {
    fn before_step(&mut self, step: u32, engine: &mut dyn Engine) {
        self.pace(step);
        let link = self.session.link;
        for TimedInput { applied, .. } in self.session.inputs(step) {
            let outcome = check(&self.job.network, &applied, &Limits::default())
                .map_err(|e| e.to_string())
                .and_then(|()| engine.apply(&applied).map_err(|e| e.to_string()));
            match outcome {
                Ok(()) => link.count(|c| c.inputs_applied += 1),
                Err(error) => {
                    tracing::debug!(%error, "live input dropped");
                    link.count(|c| c.inputs_dropped += 1);
                }
            }
        }
    }

    fn on_batch(&mut self, batch: &SpikeBatch) {
        self.session.output(batch);
    }

    fn keeps_batches(&self) -> bool {
        false
    }

    fn spike_budget(&self) -> u64 {
        self.session.progress.spike_budget()
    }

    fn over_budget(&mut self) {
        self.session.progress.over_budget();
    }

    fn keep_going(&mut self) -> bool {
        !self.session.should_stop()
    }
}

/// The engine inputs of a message's input for `step` (sequence-generator control through
/// `control`'s tuning curves); `None` for control of a job that states no design, or for a speed
/// its design cannot reach (counted dropped).
fn engine_inputs(control: Option<&mut LiveControl>, step: u32, input: LiveInput) -> Option<Vec<EngineInput>> {
    match input {
        LiveInput::SeqGen(seqgen) => control?
            .translate(step, &seqgen)
            .map_err(|error| tracing::debug!(%error, "sequence-generator control refused"))
            .ok(),
        raw => Some(raw.into_engine_input(step).into_iter().collect()),
    }
}

/// Whether a live run started at `started` must stop now, and why.
fn stop_reason(progress: &dyn Progress, link: &LiveLink, started: Instant, cap: Option<Duration>) -> Option<Stop> {
    if progress.cancelled() {
        Some(Stop::Cancelled)
    } else if let Some(silent) = link.silent_for() {
        Some(Stop::LeaseExpired(silent))
    } else {
        cap.filter(|cap| started.elapsed() > *cap).map(Stop::TimeCap)
    }
}
