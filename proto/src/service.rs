//! Types of the job services (gateway and simulation service): what clients submit and what they
//! get back, shared by the HTTP API, the command line and client libraries.

use crate::job::Job;
use serde::{Deserialize, Serialize};

/// Where a job should run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Target {
    /// The SpiNNaker2 board behind the gateway (emulated or real).
    Board,
    /// The bit-exact CPU twin.
    Sim,
    /// Whichever is available.
    Any,
}

impl Target {
    pub fn name(self) -> &'static str {
        match self {
            Target::Board => "board",
            Target::Sim => "sim",
            Target::Any => "any",
        }
    }
}

/// A job submission.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Submission {
    #[serde(default = "any_target")]
    pub target: Target,
    /// Who submits; services with authentication fill it from the credentials.
    #[serde(default)]
    pub owner: String,
    /// Higher runs first; among equal priorities the owner with the least recent board time.
    #[serde(default)]
    pub priority: i32,
    pub job: Job,
    /// Run as a live job: steered while it runs, paced, held by a lease.
    #[serde(default)]
    pub live: Option<crate::live::Live>,
}

fn any_target() -> Target {
    Target::Any
}

/// Lifecycle of a job. Terminal states: completed, failed, cancelled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JobState {
    Submitted,
    Queued,
    Mapping,
    Loading,
    Running,
    Reading,
    Completed,
    Failed,
    Cancelled,
}

impl JobState {
    pub const ALL: [JobState; 9] = [
        JobState::Submitted,
        JobState::Queued,
        JobState::Mapping,
        JobState::Loading,
        JobState::Running,
        JobState::Reading,
        JobState::Completed,
        JobState::Failed,
        JobState::Cancelled,
    ];

    pub fn name(self) -> &'static str {
        match self {
            JobState::Submitted => "submitted",
            JobState::Queued => "queued",
            JobState::Mapping => "mapping",
            JobState::Loading => "loading",
            JobState::Running => "running",
            JobState::Reading => "reading",
            JobState::Completed => "completed",
            JobState::Failed => "failed",
            JobState::Cancelled => "cancelled",
        }
    }

    pub fn parse(text: &str) -> Option<JobState> {
        JobState::ALL.into_iter().find(|s| s.name() == text)
    }

    pub fn is_terminal(self) -> bool {
        matches!(self, JobState::Completed | JobState::Failed | JobState::Cancelled)
    }
}

/// When a job entered a state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Transition {
    pub state: JobState,
    /// Milliseconds since the Unix epoch.
    pub at_ms: u64,
}

/// What a service says about one job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobStatus {
    pub id: String,
    pub owner: String,
    pub name: String,
    /// Requested target, and where it runs or ran.
    pub target: Target,
    pub runs_on: Option<Target>,
    pub state: JobState,
    pub priority: i32,
    /// Machine-readable reason of a failure or cancellation, e.g. `invalid_job`, `board_fault`.
    pub reason: Option<String>,
    pub message: Option<String>,
    pub attempts: u32,
    pub steps: u32,
    /// Spike batches stored so far.
    pub batches: u64,
    /// For a queued job: its place in the queue (1 = next) and the estimated wait before it starts,
    /// from the measured run times of recent jobs on the same runner.
    #[serde(default)]
    pub queue_position: Option<u32>,
    #[serde(default)]
    pub eta_ms: Option<u64>,
    /// A live job's counters while it runs and after.
    #[serde(default)]
    pub live: Option<crate::live::LiveCounters>,
    pub history: Vec<Transition>,
}

/// An error of the service API: a code, a message and, for a bad spec, the field path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ApiError {
    pub code: String,
    pub message: String,
    #[serde(default)]
    pub field: Option<String>,
}

/// The operator's view of a service: whether its queue runs, takes submissions, and whether the
/// board is quarantined after repeated faults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdminState {
    /// Workers take no new jobs; running jobs finish.
    pub paused: bool,
    /// New submissions are refused (`draining`); queued and running jobs go on.
    pub draining: bool,
    /// The board takes no jobs; `target: any` jobs go to the CPU twin.
    pub quarantined: bool,
    /// Board faults in a row (reset by a good board run or a release).
    pub consecutive_faults: u32,
    /// Faults in a row that quarantine the board.
    pub quarantine_after: u32,
    /// Why the board was quarantined.
    #[serde(default)]
    pub quarantine_reason: Option<String>,
}
