//! Where jobs run: the board through its transceiver, or the CPU twin.

use crate::live::{LiveLink, LiveRun, Stop};
use s2_board::host::{execute, load, read, HostError};
use s2_board::mapper::{map, MapOptions};
use s2_board::transceiver::Transceiver;
use s2_proto::live::{Live, PolarState};
use s2_proto::service::{JobState, Target};
use s2_proto::{Job, Limits, RunResult, SpikeBatch};
use s2_sim::seqgen::LiveControl;
use s2_sim::{FastEngine, Observer};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

/// Why a run did not complete.
#[derive(Debug, Clone, PartialEq)]
pub struct RunError {
    /// Machine-readable: `invalid_job`, `does_not_fit`, `board_fault`, `cancelled`.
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
    /// A live job's counters changed: tell the job's observers (its status, now and then).
    fn live_status(&mut self) {}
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
        let result = s2_sim::run_with(&mut engine, job, job.run.steps, &mut Forward(progress));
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
        let invalid = |message: String| RunError { reason: "invalid_job", message, retryable: false };
        let mut engine = FastEngine::new(job, &Limits::default()).map_err(|e| invalid(e.to_string()))?;
        let control = match &live.seqgen {
            Some(spec) => Some(LiveControl::new(spec, job).map_err(|e| invalid(format!("live.seqgen: {e}")))?),
            None => None,
        };
        progress.phase(JobState::Running);
        let mut run = LiveRun::new(job, live, link, progress, control, cap);
        let result = s2_sim::run_with(&mut engine, job, job.run.steps, &mut run);
        match run.stop {
            None => Ok((result, None)),
            Some(Stop::Cancelled) => Err(cancelled()),
            Some(Stop::LeaseExpired(silent)) => Ok((
                result,
                Some(("lease_expired", format!("no sign of life from the owner for {} ms", silent.as_millis()))),
            )),
            Some(Stop::TimeCap(cap)) => {
                Ok((result, Some(("time_cap", format!("live jobs run at most {} s here", cap.as_secs())))))
            }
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
        let fault =
            |e: &dyn std::fmt::Display| RunError { reason: "board_fault", message: e.to_string(), retryable: true };
        progress.phase(JobState::Mapping);
        let mapping = map(job, &self.options).map_err(|e| match e {
            s2_board::mapper::MapError::Invalid(errors) => {
                RunError { reason: "invalid_job", message: errors.to_string(), retryable: false }
            }
            other => RunError { reason: "does_not_fit", message: other.to_string(), retryable: false },
        })?;
        self.pes_in_use.store(mapping.images.len(), Ordering::SeqCst);
        let _occupied = Occupied(&self.pes_in_use);
        let mut board = Transceiver::open(self.addr).map_err(|e| fault(&e))?;
        progress.phase(JobState::Loading);
        load(&mut board, &mapping).map_err(|e| fault(&e))?;
        if progress.cancelled() {
            return Err(cancelled());
        }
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
}

/// Stop asking after this many attempts at a retryable failure.
pub const MAX_ATTEMPTS: u32 = 3;
