//! The bit-exact CPU twin: the fast engine, batch and live.

use super::{ended_early, live_control, LiveOutcome, RunFailure, Runner};
use crate::live::{LiveLink, LiveRun, LiveSession, Stop};
use crate::progress::Progress;
use s2_engine::{FastEngine, Observer};
use s2_proto::live::Live;
use s2_proto::service::{JobState, Target};
use s2_proto::{RunResult, SpikeBatch, ValidJob};
use std::time::Duration;

/// The bit-exact CPU twin.
pub struct SimRunner;

/// Hands an engine run's batches to the runner's [`Progress`].
struct Forward<'a>(&'a mut dyn Progress);

impl Observer for Forward<'_> {
    fn on_batch(&mut self, batch: &SpikeBatch) {
        self.0.batch(batch);
    }
    fn keeps_batches(&self) -> bool {
        false
    }
    fn spike_budget(&self) -> u64 {
        self.0.spike_budget()
    }
    fn over_budget(&mut self) {
        self.0.over_budget();
    }
    fn keep_going(&mut self) -> bool {
        !self.0.cancelled()
    }
}

impl Runner for SimRunner {
    fn target(&self) -> Target {
        Target::Sim
    }

    fn run(&self, job: &ValidJob, progress: &mut dyn Progress) -> Result<RunResult, RunFailure> {
        let mut engine = FastEngine::new(job);
        progress.phase(JobState::Running);
        let result = s2_engine::run_with(&mut engine, job, job.run.steps, &mut Forward(progress));
        if progress.cancelled() {
            return Err(RunFailure::Cancelled);
        }
        Ok(result)
    }

    fn runs_live(&self) -> bool {
        true
    }

    fn run_live(
        &self,
        job: &ValidJob,
        live: &Live,
        link: &LiveLink,
        cap: Option<Duration>,
        progress: &mut dyn Progress,
    ) -> Result<LiveOutcome, RunFailure> {
        let mut engine = FastEngine::new(job);
        let control = live_control(live, job)?;
        progress.phase(JobState::Running);
        let mut run = LiveRun::new(job, live, LiveSession::new(job, link, progress, control, cap));
        let result = s2_engine::run_with(&mut engine, job, job.run.steps, &mut run);
        match run.session.stop {
            Some(Stop::Cancelled) => Err(RunFailure::Cancelled),
            stopped => Ok((result, ended_early(stopped))),
        }
    }
}
