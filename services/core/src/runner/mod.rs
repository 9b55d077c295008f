//! Where jobs run, behind one [`Runner`] trait: the board through its transceiver
//! ([`BoardRunner`]) or the bit-exact CPU twin ([`SimRunner`]).

mod board;
mod sim;

pub use board::BoardRunner;
pub use sim::SimRunner;

use crate::live::{LiveLink, Stop};
use crate::progress::Progress;
use s2_engine::seqgen::LiveControl;
use s2_proto::live::Live;
use s2_proto::service::{Reason, Target};
use s2_proto::{Job, RunResult, ValidJob};
use std::time::Duration;

/// Stop asking after this many attempts at a retryable failure.
pub const MAX_ATTEMPTS: u32 = 3;

/// A job that was running through this many crashes of the service is taken as their cause.
/// After its first it runs alone, never packed with other jobs, so that the crashes it is
/// charged with are of runs it alone could have caused.
pub const MAX_CRASHES: u32 = 2;

/// Why a run did not complete.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RunFailure {
    /// The job cannot run as specified here.
    #[error("{0}")]
    InvalidJob(String),
    /// The job does not fit on the chip.
    #[error("{0}")]
    DoesNotFit(String),
    /// The board did not do what it was asked.
    #[error("{0}")]
    BoardFault(String),
    /// Cancelled by request.
    #[error("cancelled by request")]
    Cancelled,
    /// A live job's owner never came.
    #[error("{0}")]
    LeaseExpired(String),
    /// The runner does not run this kind of job.
    #[error("{0}")]
    Unsupported(String),
    /// The job passed one of its output limits (named in the message).
    #[error("{} exceeded: {}", .0.limit, .0.message)]
    LimitExceeded(crate::limits::Exceeded),
}

impl RunFailure {
    /// The reason recorded with the job.
    pub fn reason(&self) -> Reason {
        match self {
            RunFailure::InvalidJob(_) => Reason::InvalidJob,
            RunFailure::DoesNotFit(_) => Reason::DoesNotFit,
            RunFailure::BoardFault(_) => Reason::BoardFault,
            RunFailure::Cancelled => Reason::Cancelled,
            RunFailure::LeaseExpired(_) => Reason::LeaseExpired,
            RunFailure::Unsupported(_) => Reason::Unsupported,
            RunFailure::LimitExceeded(_) => Reason::LimitExceeded,
        }
    }

    /// Whether another attempt may succeed.
    pub fn retryable(&self) -> bool {
        matches!(self, RunFailure::BoardFault(_))
    }

    /// Whether the job ends cancelled rather than failed.
    pub fn cancels(&self) -> bool {
        matches!(self, RunFailure::Cancelled | RunFailure::LeaseExpired(_))
    }
}

/// Why a live run ended before its last step although it completed: the reason and a message.
pub type EarlyEnd = (Reason, String);

/// How a live run ended when it was not cut short by a failure: its result, and why it stopped
/// before its step cap (`lease_expired`, `time_cap`) if it did.
pub type LiveOutcome = (RunResult, Option<EarlyEnd>);

/// Where jobs run.
pub trait Runner: Send + Sync {
    /// The target this runner is.
    fn target(&self) -> Target;
    /// Run a batch job.
    fn run(&self, job: &ValidJob, progress: &mut dyn Progress) -> Result<RunResult, RunFailure>;
    /// Whether [`Runner::run_live`] runs live jobs.
    fn runs_live(&self) -> bool {
        false
    }

    /// Run a live job: inputs through `link`, stopped by its lease or the admin's `cap`.
    fn run_live(
        &self,
        _job: &ValidJob,
        _live: &Live,
        _link: &LiveLink,
        _cap: Option<Duration>,
        _progress: &mut dyn Progress,
    ) -> Result<LiveOutcome, RunFailure> {
        Err(RunFailure::Unsupported(format!("the {} runner takes no live jobs", self.target().name())))
    }

    /// Whether the batch jobs `jobs` fit one run of this runner together (packing several
    /// users' small jobs into one chip run; for one job, whether the runner packs at all);
    /// false for runners that run one job at a time.
    fn packs(&self, _jobs: &[&ValidJob]) -> bool {
        false
    }

    /// Run batch jobs that [`Runner::packs`] together, each reporting to its own progress
    /// (cancelled, limited, streamed and stored on its own); a result per job, in order.
    fn run_packed(&self, jobs: &[&ValidJob], progress: &mut [&mut dyn Progress]) -> Vec<Result<RunResult, RunFailure>> {
        jobs.iter().zip(progress).map(|(job, progress)| self.run(job, *progress)).collect()
    }

    /// The board the runner drives, for `/v1/board`; `None` for the CPU twin.
    fn status(&self) -> Option<s2_proto::service::BoardStatus> {
        None
    }

    /// How the runner maps jobs onto its board; `None` for the CPU twin.
    fn map_options(&self) -> Option<s2_board::mapper::MapOptions> {
        None
    }

    /// The tick the runner paces its board at; `None` when it runs free (or has no board).
    fn pace(&self) -> Option<Duration> {
        None
    }
}

/// The sequence generator's live control, when the live settings state its design.
fn live_control(live: &Live, job: &Job) -> Result<Option<LiveControl>, RunFailure> {
    live.seqgen
        .as_ref()
        .map(|spec| LiveControl::new(spec, job).map_err(|e| RunFailure::InvalidJob(format!("live.seqgen: {e}"))))
        .transpose()
}

/// Why a live run that was not cancelled ended before its last step.
fn ended_early(stopped: Option<Stop>) -> Option<EarlyEnd> {
    match stopped? {
        Stop::Cancelled => None,
        Stop::LeaseExpired(silent) => {
            Some((Reason::LeaseExpired, format!("no sign of life from the owner for {} ms", silent.as_millis())))
        }
        Stop::TimeCap(cap) => Some((Reason::TimeCap, format!("live jobs run at most {} s here", cap.as_secs()))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_board_faults_are_retried_and_only_cancellations_and_lost_owners_cancel() {
        let cases = [
            (RunFailure::BoardFault("x".into()), Reason::BoardFault, true, false),
            (RunFailure::InvalidJob("x".into()), Reason::InvalidJob, false, false),
            (RunFailure::DoesNotFit("x".into()), Reason::DoesNotFit, false, false),
            (RunFailure::Cancelled, Reason::Cancelled, false, true),
            (RunFailure::LeaseExpired("x".into()), Reason::LeaseExpired, false, true),
            (RunFailure::Unsupported("x".into()), Reason::Unsupported, false, false),
        ];
        for (failure, reason, retryable, cancels) in cases {
            assert_eq!((failure.reason(), failure.retryable(), failure.cancels()), (reason, retryable, cancels));
        }
    }
}
