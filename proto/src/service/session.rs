//! Board sessions: a runner (a board, or a simulation worker) held by one user for a while, so
//! that many short runs start at once on it, without queueing behind other users' jobs, and the
//! network stays loaded between them. A session is granted like a job (its place in the queue,
//! priority, fair share) and its whole held time counts as the owner's board time.

use super::Target;
use serde::{Deserialize, Serialize};

/// Longest time a session may be held, by default (a service may allow more or less).
pub const DEFAULT_MAX_SESSION_MS: u64 = 3_600_000;
/// A session with no run for this long is closed, unless it asks for another idle timeout.
pub const DEFAULT_SESSION_IDLE_MS: u64 = 300_000;
/// Shortest time limit and idle timeout a session may ask for.
pub const MIN_SESSION_MS: u64 = 100;

/// What a user asks for when opening a session.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SessionRequest {
    /// Where the session's runs go (default `board`).
    #[serde(default = "board_target")]
    pub target: Target,
    /// The longest the session is held once granted, in milliseconds (default and most: the
    /// service's `max_session_ms`).
    #[serde(default)]
    pub limit_ms: Option<u64>,
    /// The session closes after this long without a run, in milliseconds (default five minutes,
    /// at most its time limit).
    #[serde(default)]
    pub idle_ms: Option<u64>,
    /// Its place in the queue among the owner's jobs and sessions, as a job's priority.
    #[serde(default)]
    pub priority: i32,
}

fn board_target() -> Target {
    Target::Board
}

impl Default for SessionRequest {
    fn default() -> Self {
        SessionRequest { target: Target::Board, limit_ms: None, idle_ms: None, priority: 0 }
    }
}

/// Where a session is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum SessionState {
    /// Waiting for its runner, in the queue with the jobs.
    Queued,
    /// Holding its runner: runs submitted in it start at once.
    Open,
    /// Ended; `ended` says why. Its finished runs are kept as jobs.
    Closed,
}

impl SessionState {
    /// The state as written on the wire and in the store.
    pub fn name(self) -> &'static str {
        match self {
            SessionState::Queued => "queued",
            SessionState::Open => "open",
            SessionState::Closed => "closed",
        }
    }

    /// The state named `text`, if any.
    pub fn parse(text: &str) -> Option<SessionState> {
        [SessionState::Queued, SessionState::Open, SessionState::Closed].into_iter().find(|s| s.name() == text)
    }
}

/// Why a session closed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum SessionEnd {
    /// Its owner closed it.
    Closed,
    /// An admin ended it.
    Ended,
    /// It had no run for its idle timeout.
    Idle,
    /// It reached its time limit.
    Limit,
    /// The service holding it stopped (it was not recovered: its runner's state went with it).
    Interrupted,
}

impl SessionEnd {
    /// Every reason.
    pub const ALL: [SessionEnd; 5] =
        [SessionEnd::Closed, SessionEnd::Ended, SessionEnd::Idle, SessionEnd::Limit, SessionEnd::Interrupted];

    /// The reason as written on the wire and in the store.
    pub fn name(self) -> &'static str {
        match self {
            SessionEnd::Closed => "closed",
            SessionEnd::Ended => "ended",
            SessionEnd::Idle => "idle",
            SessionEnd::Limit => "limit",
            SessionEnd::Interrupted => "interrupted",
        }
    }

    /// The reason named `text`, if any.
    pub fn parse(text: &str) -> Option<SessionEnd> {
        SessionEnd::ALL.into_iter().find(|s| s.name() == text)
    }
}

/// A session as the service reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SessionStatus {
    /// Its id, given at opening.
    pub id: String,
    /// Who holds it.
    pub owner: String,
    /// Where its runs go, as asked.
    pub target: Target,
    /// The runner it holds, once granted.
    #[serde(default)]
    pub runs_on: Option<Target>,
    /// Where it is in its life.
    pub state: SessionState,
    /// Why it closed.
    #[serde(default)]
    pub ended: Option<SessionEnd>,
    /// Its time limit once granted, in milliseconds.
    pub limit_ms: u64,
    /// Its idle timeout, in milliseconds.
    pub idle_ms: u64,
    /// When it was asked for (milliseconds since the Unix epoch).
    pub created_ms: u64,
    /// When it was granted.
    #[serde(default)]
    pub opened_ms: Option<u64>,
    /// When it closed.
    #[serde(default)]
    pub closed_ms: Option<u64>,
    /// Milliseconds it has held its runner so far (what its owner is charged).
    pub held_ms: u64,
    /// Milliseconds of that its runs took, from their start to their end.
    pub run_ms: u64,
    /// Runs submitted in it.
    pub runs: u64,
}
