//! Live jobs inside a service: the link between a running live job and its owner (inputs in,
//! lease, counters), and the observer that applies inputs before each step, paces the ticks,
//! and decodes the sequence generator's polar state after each batch.

use crate::runner::Progress;
use s2_proto::live::{check, Applied, EngineInput, Live, LiveCounters, LiveInput, LiveMessage};
use s2_proto::{Job, Limits, SpikeBatch};
use s2_sim::seqgen::{LiveControl, PolarDecoder};
use s2_sim::{Engine, Observer};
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
}

#[derive(Debug)]
struct LinkState {
    pending: VecDeque<LiveMessage>,
    counters: LiveCounters,
    /// The next sequence number expected from the owner.
    next_seq: u64,
    /// Whether the owner's lease liveliness token is present.
    token: bool,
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
                last_sign: Instant::now(),
            }),
        }
    }

    /// A message from the owner: queued for the next step, and a sign of life.
    pub fn push(&self, message: LiveMessage) {
        let mut state = self.state.lock().unwrap();
        state.last_sign = Instant::now();
        if message.seq > state.next_seq {
            state.counters.input_gaps += message.seq - state.next_seq;
        }
        state.next_seq = state.next_seq.max(message.seq + 1);
        if matches!(message.input, LiveInput::KeepAlive) {
            return;
        }
        if state.pending.len() >= MAX_PENDING {
            state.counters.inputs_dropped += 1;
        } else {
            state.pending.push_back(message);
        }
    }

    /// The owner's lease token appeared or went away.
    pub fn token(&self, present: bool) {
        let mut state = self.state.lock().unwrap();
        state.token = present;
        state.last_sign = Instant::now();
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

/// Drives a live run: an [`Observer`] of `s2_sim::run_with`.
pub struct LiveRun<'a> {
    job: &'a Job,
    link: &'a LiveLink,
    progress: &'a mut dyn Progress,
    control: Option<LiveControl>,
    decoder: Option<PolarDecoder>,
    tick: Option<Duration>,
    started: Instant,
    cap: Option<Duration>,
    /// When the status (with the counters) was last published.
    told: Instant,
    pub stop: Option<Stop>,
}

/// How often a live job publishes its status with the counters.
const STATUS_EVERY: Duration = Duration::from_secs(1);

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
            told: Instant::now(),
            stop: None,
        }
    }

    /// The engine inputs of a message for `step`; `None` for one the job cannot take.
    fn resolve(&mut self, step: u32, input: LiveInput) -> Option<Vec<EngineInput>> {
        match input {
            LiveInput::Inject { population, neurons } => Some(vec![EngineInput::Inject { population, neurons }]),
            LiveInput::SetGenerators { population, generators } => {
                Some(vec![EngineInput::SetGenerators { population, generators }])
            }
            LiveInput::SeqGen(control) => self.control.as_mut().map(|c| c.translate(step, &control)),
            LiveInput::KeepAlive => Some(Vec::new()),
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
            let Some(inputs) = self.resolve(at, message.input) else {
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
        if self.told.elapsed() > STATUS_EVERY {
            self.told = Instant::now();
            self.progress.live_status();
        }
    }

    fn keep_going(&mut self) -> bool {
        self.stop = if self.progress.cancelled() {
            Some(Stop::Cancelled)
        } else if let Some(silent) = self.link.silent_for() {
            Some(Stop::LeaseExpired(silent))
        } else {
            self.cap.filter(|cap| self.started.elapsed() > *cap).map(Stop::TimeCap)
        };
        self.stop.is_none()
    }
}
