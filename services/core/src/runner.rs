//! Where jobs run: the board through its transceiver, or the CPU twin.

use crate::live::{stop_reason, BoardLive, LiveLink, LiveRun, Stop};
use s2_board::host::{execute, load, read, HostError};
use s2_board::mapper::{map, MapOptions, Mapping};
use s2_board::transceiver::Transceiver;
use s2_proto::live::{Live, PolarState};
use s2_proto::service::{JobState, Target};
use s2_proto::{Job, Limits, RunResult, SpikeBatch};
use s2_engine::seqgen::LiveControl;
use s2_engine::{FastEngine, Observer};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// Why a run did not complete.
#[derive(Debug, Clone, PartialEq)]
pub struct RunError {
    /// Machine-readable: `invalid_job`, `does_not_fit`, `board_fault`, `cancelled`, `lease_expired`.
    pub reason: &'static str,
    pub message: String,
    /// Whether another attempt may succeed.
    pub retryable: bool,
}

/// What a runner reports while it works.
pub trait Progress {
    fn phase(&mut self, state: JobState);
    fn batch(&mut self, batch: &SpikeBatch);
    /// A live sequence generator's decoded state.
    fn polar(&mut self, _state: &PolarState) {}
    fn cancelled(&self) -> bool;
}

/// How a live run ended when it was not cut short by an error: its result, and why it stopped
/// before its step cap (`lease_expired`, `time_cap`) if it did.
pub type LiveOutcome = (RunResult, Option<(&'static str, String)>);

pub trait Runner: Send + Sync {
    fn target(&self) -> Target;
    fn run(&self, job: &Job, progress: &mut dyn Progress) -> Result<RunResult, RunError>;
    /// Whether [`Runner::run_live`] runs live jobs.
    fn runs_live(&self) -> bool {
        false
    }

    /// Run a live job: inputs through `link`, stopped by its lease or the admin's `cap`.
    fn run_live(
        &self,
        _job: &Job,
        _live: &Live,
        _link: &LiveLink,
        _cap: Option<Duration>,
        _progress: &mut dyn Progress,
    ) -> Result<LiveOutcome, RunError> {
        Err(RunError {
            reason: "unsupported",
            message: format!("the {} runner takes no live jobs", self.target().name()),
            retryable: false,
        })
    }
    /// What the runner is doing, for `/v1/board`.
    fn status(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
}

fn cancelled() -> RunError {
    RunError { reason: "cancelled", message: "cancelled by request".into(), retryable: false }
}

/// The bit-exact CPU twin.
pub struct SimRunner;

struct Forward<'a>(&'a mut dyn Progress);

impl Observer for Forward<'_> {
    fn on_batch(&mut self, batch: &SpikeBatch) {
        self.0.batch(batch);
    }
    fn keep_going(&mut self) -> bool {
        !self.0.cancelled()
    }
}

impl Runner for SimRunner {
    fn target(&self) -> Target {
        Target::Sim
    }

    fn run(&self, job: &Job, progress: &mut dyn Progress) -> Result<RunResult, RunError> {
        let mut engine = FastEngine::new(job, &Limits::default()).map_err(|e| RunError {
            reason: "invalid_job",
            message: e.to_string(),
            retryable: false,
        })?;
        progress.phase(JobState::Running);
        let result = s2_engine::run_with(&mut engine, job, job.run.steps, &mut Forward(progress));
        if progress.cancelled() {
            return Err(cancelled());
        }
        Ok(result)
    }

    fn runs_live(&self) -> bool {
        true
    }

    fn run_live(
        &self,
        job: &Job,
        live: &Live,
        link: &LiveLink,
        cap: Option<Duration>,
        progress: &mut dyn Progress,
    ) -> Result<LiveOutcome, RunError> {
        let mut engine = FastEngine::new(job, &Limits::default()).map_err(|e| invalid(e.to_string()))?;
        let control = live_control(live, job)?;
        progress.phase(JobState::Running);
        let mut run = LiveRun::new(job, live, link, progress, control, cap);
        let result = s2_engine::run_with(&mut engine, job, job.run.steps, &mut run);
        match run.stop {
            Some(Stop::Cancelled) => Err(cancelled()),
            stopped => Ok((result, ended_early(stopped))),
        }
    }
}

/// The board behind a transceiver address (the emulator or hardware; the runner cannot tell).
pub struct BoardRunner {
    pub addr: SocketAddr,
    pub options: MapOptions,
    pub tick_period: Option<Duration>,
    /// PEs the running job occupies (0 when idle).
    pub pes_in_use: AtomicUsize,
}

impl BoardRunner {
    pub fn new(addr: SocketAddr, options: MapOptions, tick_period: Option<Duration>) -> BoardRunner {
        BoardRunner { addr, options, tick_period, pes_in_use: AtomicUsize::new(0) }
    }
}

/// Marks the board idle again however a run ends.
struct Occupied<'a>(&'a AtomicUsize);

impl Drop for Occupied<'_> {
    fn drop(&mut self) {
        self.0.store(0, Ordering::SeqCst);
    }
}

impl Runner for BoardRunner {
    fn target(&self) -> Target {
        Target::Board
    }

    fn status(&self) -> serde_json::Value {
        let pes = self.pes_in_use.load(Ordering::SeqCst);
        serde_json::json!({
            "board": self.addr.to_string(),
            "state": if pes > 0 { "running" } else { "idle" },
            "pes_in_use": pes,
        })
    }

    fn run(&self, job: &Job, progress: &mut dyn Progress) -> Result<RunResult, RunError> {
        let (mut board, mapping, _occupied) = self.prepare(job, progress)?;
        progress.phase(JobState::Running);
        match execute(&mut board, &mapping, self.tick_period, &|| progress.cancelled()) {
            Ok(_) => {}
            Err(HostError::Cancelled) => return Err(cancelled()),
            Err(e) => return Err(fault(&e)),
        }
        progress.phase(JobState::Reading);
        let result = read(&mut board, job, &mapping, &mut |batch| progress.batch(batch)).map_err(|e| fault(&e))?;
        Ok(result)
    }

    fn runs_live(&self) -> bool {
        true
    }

    fn run_live(
        &self,
        job: &Job,
        live: &Live,
        link: &LiveLink,
        cap: Option<Duration>,
        progress: &mut dyn Progress,
    ) -> Result<LiveOutcome, RunError> {
        let tick = live.tick_us.map(|us| Duration::from_micros(us as u64)).ok_or_else(|| {
            invalid(
                "live.tick_us: a live job on the board needs a tick period (inputs must reach it before their tick)",
            )
        })?;
        let control = live_control(live, job)?;
        let (mut board, mapping, _occupied) = self.prepare(job, progress)?;
        progress.phase(JobState::Running);
        let started = Instant::now();
        let mut run = BoardLive { job, mapping: &mapping, link, control, cap };
        let stopped =
            run.run(&mut board, tick, progress, &mut |p| stop_reason(p, link, started, cap)).map_err(|e| fault(&e))?;
        if stopped == Some(Stop::Cancelled) {
            return Err(cancelled());
        }
        progress.phase(JobState::Reading);
        // DRAM holds every tick that ran: the result, and the batches any lost datagram left short.
        let status = board.status().map_err(|e| fault(&e))?;
        // Ticks the chip ran late, held at its grant or behind its clock, count as late ticks.
        link.count(|c| c.late_ticks = status.deadline_misses as u64);
        let ticks = status.ticks;
        let ran = Mapping { steps: ticks, ..mapping.clone() };
        let lost = link.counters().outputs_dropped > 0;
        let result = read(&mut board, job, &ran, &mut |batch| {
            if lost {
                progress.batch(batch)
            }
        })
        .map_err(|e| fault(&e))?;
        Ok((result, ended_early(stopped)))
    }
}

impl BoardRunner {
    /// Map and load `job`; the guard marks the board idle again when dropped.
    fn prepare(
        &self,
        job: &Job,
        progress: &mut dyn Progress,
    ) -> Result<(Transceiver, Mapping, Occupied<'_>), RunError> {
        progress.phase(JobState::Mapping);
        let mapping = map(job, &self.options).map_err(|e| match e {
            s2_board::mapper::MapError::Invalid(errors) => invalid(errors.to_string()),
            other => RunError { reason: "does_not_fit", message: other.to_string(), retryable: false },
        })?;
        self.pes_in_use.store(mapping.images.len(), Ordering::SeqCst);
        let occupied = Occupied(&self.pes_in_use);
        let mut board = Transceiver::open(self.addr).map_err(|e| fault(&e))?;
        progress.phase(JobState::Loading);
        load(&mut board, &mapping).map_err(|e| fault(&e))?;
        if progress.cancelled() {
            return Err(cancelled());
        }
        Ok((board, mapping, occupied))
    }
}

fn fault(e: &dyn std::fmt::Display) -> RunError {
    RunError { reason: "board_fault", message: e.to_string(), retryable: true }
}

fn invalid(message: impl Into<String>) -> RunError {
    RunError { reason: "invalid_job", message: message.into(), retryable: false }
}

/// The sequence generator's live control, when the live settings state its design.
fn live_control(live: &Live, job: &Job) -> Result<Option<LiveControl>, RunError> {
    live.seqgen
        .as_ref()
        .map(|spec| LiveControl::new(spec, job).map_err(|e| invalid(format!("live.seqgen: {e}"))))
        .transpose()
}

/// Why a live run that was not cancelled ended before its last step, as a reason and message.
fn ended_early(stopped: Option<Stop>) -> Option<(&'static str, String)> {
    match stopped? {
        Stop::Cancelled => None,
        Stop::LeaseExpired(silent) => {
            Some(("lease_expired", format!("no sign of life from the owner for {} ms", silent.as_millis())))
        }
        Stop::TimeCap(cap) => Some(("time_cap", format!("live jobs run at most {} s here", cap.as_secs()))),
    }
}

/// Stop asking after this many attempts at a retryable failure.
pub const MAX_ATTEMPTS: u32 = 3;
