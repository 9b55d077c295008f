//! Types of the job services (gateway and simulation service): what clients submit and what they
//! get back, shared by the HTTP API, the command line and client libraries.

use crate::job::Job;
use serde::{Deserialize, Serialize};

/// Where a job should run; written `board`, `sim`, `any` or `board:NAME`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Target {
    /// Any SpiNNaker2 board of the lab (emulated or real).
    Board,
    /// The bit-exact CPU twin.
    Sim,
    /// Whichever can start it first.
    Any,
    /// The board of the lab's gateway of this name (see [`LabMember`]).
    OnBoard(MemberName),
}

impl Target {
    /// The target as written on the wire: `board`, `sim`, `any` or `board:NAME`.
    pub fn name(&self) -> std::borrow::Cow<'static, str> {
        match self {
            Target::Board => "board".into(),
            Target::Sim => "sim".into(),
            Target::Any => "any".into(),
            Target::OnBoard(name) => format!("board:{}", name.as_str()).into(),
        }
    }

    /// The target a name writes; `None` for none.
    pub fn parse(text: &str) -> Option<Target> {
        match text {
            "board" => Some(Target::Board),
            "sim" => Some(Target::Sim),
            "any" => Some(Target::Any),
            _ => MemberName::new(text.strip_prefix("board:")?).ok().map(Target::OnBoard),
        }
    }

    /// Whether the job runs on a board (any, or a named one).
    pub fn is_board(&self) -> bool {
        matches!(self, Target::Board | Target::OnBoard(_))
    }
}

impl std::fmt::Display for Target {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name())
    }
}

impl std::str::FromStr for Target {
    type Err = String;

    fn from_str(text: &str) -> Result<Target, String> {
        Target::parse(text).ok_or_else(|| {
            format!("{text:?} is not a target: board, sim, any, or board:NAME with a lab service's name ({MEMBER_NAME_RULE})")
        })
    }
}

impl Serialize for Target {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(&self.name())
    }
}

impl<'de> Deserialize<'de> for Target {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Target, D::Error> {
        let text = std::borrow::Cow::<'de, str>::deserialize(deserializer)?;
        text.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(feature = "openapi")]
impl utoipa::PartialSchema for Target {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        utoipa::openapi::ObjectBuilder::new()
            .schema_type(utoipa::openapi::schema::Type::String)
            .pattern(Some(TARGET_PATTERN))
            .description(Some(
                "`board` (any board of the lab), `sim`, `any`, or `board:NAME` (the board of the lab's gateway NAME)",
            ))
            .into()
    }
}

#[cfg(feature = "openapi")]
impl utoipa::ToSchema for Target {}

/// What a target's text matches.
pub const TARGET_PATTERN: &str = "^(board|sim|any|board:[A-Za-z0-9_-]{1,32})$";

/// What a lab service's name may be.
pub const MEMBER_NAME_RULE: &str = "1 to 32 letters, digits, `-` and `_`";

/// A lab service's name: 1 to 32 ASCII letters, digits, `-` and `_` (a chunk of a zenoh key, a
/// target's suffix), held inline so that a [`Target`] stays `Copy`.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct MemberName {
    bytes: [u8; 32],
    len: u8,
}

impl MemberName {
    /// `text` as a name, or why it is none.
    pub fn new(text: &str) -> Result<MemberName, String> {
        let fits =
            (1..=32).contains(&text.len()) && text.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
        if !fits {
            return Err(format!("{text:?} is not a lab service's name: {MEMBER_NAME_RULE}"));
        }
        let mut bytes = [0; 32];
        bytes[..text.len()].copy_from_slice(text.as_bytes());
        Ok(MemberName { bytes, len: text.len() as u8 })
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        std::str::from_utf8(&self.bytes[..self.len as usize]).expect("made from ASCII")
    }
}

impl std::fmt::Debug for MemberName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.as_str())
    }
}

/// A job submission.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Submission {
    /// Where the job should run (default `any`).
    #[serde(default = "any_target")]
    pub target: Target,
    /// Who submits; services with authentication fill it from the credentials.
    #[serde(default)]
    pub owner: String,
    /// Higher runs first; among equal priorities the owner with the least recent board time.
    #[serde(default)]
    pub priority: i32,
    /// The job to run; it is validated at submission.
    pub job: Job,
    /// Run as a live job: steered while it runs, paced, held by a lease.
    #[serde(default)]
    pub live: Option<crate::live::Live>,
    /// How the job's zenoh publications (events, spikes, polar states) are encoded. Default:
    /// `json` for a submission that came as a JSON zenoh query, `postcard` otherwise.
    #[serde(default)]
    pub publication_encoding: Option<crate::codec::PayloadEncoding>,
    /// Makes a retried submission safe (over HTTP also the `Idempotency-Key` header): a
    /// submission of the owner's with a key it used before is answered with that job, not run
    /// again — and refused (`idempotency_conflict`) if it differs (its target, priority, job or
    /// live settings; not the encoding of its publications). At most
    /// [`MAX_IDEMPOTENCY_KEY`] bytes of visible ASCII, e.g. a UUID.
    #[serde(default)]
    pub idempotency_key: Option<String>,
}

/// Longest idempotency key, in bytes.
pub const MAX_IDEMPOTENCY_KEY: usize = 128;

impl Submission {
    /// `job` for `target`: of the caller, at priority 0, a batch job, publishing by default.
    pub fn new(target: Target, job: Job) -> Submission {
        Submission {
            target,
            owner: String::new(),
            priority: 0,
            job,
            live: None,
            publication_encoding: None,
            idempotency_key: None,
        }
    }

    /// Why `key` cannot be an idempotency key, if it cannot.
    pub fn check_idempotency_key(key: &str) -> Result<(), String> {
        if key.is_empty() || key.len() > MAX_IDEMPOTENCY_KEY {
            return Err(format!("{} bytes; a key has 1 to {MAX_IDEMPOTENCY_KEY}", key.len()));
        }
        match key.chars().find(|c| !c.is_ascii_graphic()) {
            Some(c) => Err(format!("{c:?} is not visible ASCII")),
            None => Ok(()),
        }
    }
}

fn any_target() -> Target {
    Target::Any
}

/// Lifecycle of a job. Terminal states: completed, failed, cancelled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum JobState {
    /// Accepted by the service; recorded once, at submission.
    Submitted,
    /// Waiting for a worker.
    Queued,
    /// Being placed onto the board's processing elements (board runs only).
    Mapping,
    /// Being loaded onto the board (board runs only).
    Loading,
    /// Being stepped by an engine or the board.
    Running,
    /// Results being read back from the board (board runs only).
    Reading,
    /// Ended with a result; a live job that stopped early says why in `reason`.
    Completed,
    /// Ended without a result; `reason` and `message` say why.
    Failed,
    /// Cancelled by its owner or an admin before it completed.
    Cancelled,
}

impl JobState {
    /// Every state, in lifecycle order.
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

    /// The state as written on the wire and in queries, e.g. `queued`.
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

    /// The state named `text` (as `name` writes it), if any.
    pub fn parse(text: &str) -> Option<JobState> {
        JobState::ALL.into_iter().find(|s| s.name() == text)
    }

    /// Whether the state is final: completed, failed or cancelled.
    pub fn is_terminal(self) -> bool {
        matches!(self, JobState::Completed | JobState::Failed | JobState::Cancelled)
    }
}

/// When a job entered a state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Transition {
    /// The state the job entered.
    pub state: JobState,
    /// Milliseconds since the Unix epoch.
    pub at_ms: u64,
}

/// What a service says about one job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct JobStatus {
    /// Job id the service assigned at submission (the time in hex milliseconds, a dash, a 4-hex-digit counter).
    pub id: String,
    /// User who owns the job.
    pub owner: String,
    /// The job's `name`.
    pub name: String,
    /// Requested target, and where it runs or ran.
    pub target: Target,
    /// Where the job runs or ran, `board` or `sim`; absent until a worker takes it.
    pub runs_on: Option<Target>,
    /// The lab's service that took it last (see [`LabMember`]); absent until one does.
    #[serde(default)]
    pub ran_by: Option<String>,
    /// The job's current state.
    pub state: JobState,
    /// Priority given at submission; higher runs first.
    pub priority: i32,
    /// Why a job failed or was cancelled, or why a live job ended before its last step.
    pub reason: Option<Reason>,
    /// Human-readable detail of the reason, e.g. the board's error.
    pub message: Option<String>,
    /// Times a worker has started the job (board faults are retried).
    pub attempts: u32,
    /// Steps the job runs: its `run.steps`.
    pub steps: u32,
    /// Spike batches stored so far.
    pub batches: u64,
    /// For a queued job: its place in the queue (1 = next) and the estimated wait before it starts,
    /// from the measured run times of recent jobs on the same runner.
    #[serde(default)]
    pub queue_position: Option<u32>,
    /// Estimated wait in milliseconds before a queued job starts.
    #[serde(default)]
    pub eta_ms: Option<u64>,
    /// A live job's counters while it runs and after.
    #[serde(default)]
    pub live: Option<crate::live::LiveCounters>,
    /// Whether the owner pinned the job: it is kept past the service's retention.
    #[serde(default)]
    pub pinned: bool,
    /// How the job's zenoh publications are encoded (the submission's choice).
    #[serde(default)]
    pub publication_encoding: crate::codec::PayloadEncoding,
    /// Every state the job entered, oldest first, with its time.
    pub history: Vec<Transition>,
}

/// Why a job failed, was cancelled, or (a live job) ended before its last step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Reason {
    /// The job cannot run as specified (e.g. a live job on the board without a tick period).
    InvalidJob,
    /// The job does not fit on the chip.
    DoesNotFit,
    /// The board did not do what it was asked (retried up to the attempt limit).
    BoardFault,
    /// Cancelled by its owner or an admin.
    Cancelled,
    /// A live job's owner was gone for longer than its lease.
    LeaseExpired,
    /// A live job reached the service's longest wall time.
    TimeCap,
    /// The runner does not run this kind of job.
    Unsupported,
    /// The service stopped during a live run, which cannot be rerun.
    Interrupted,
    /// The job passed one of its output limits; the message names it (e.g.
    /// `max_spikes_per_job`). Its batches up to the limit are kept.
    LimitExceeded,
    /// The service stopped (crashed or was killed) each time the job ran, up to the limit: the
    /// job is taken as the cause and not run again.
    CrashedService,
}

impl Reason {
    /// Every reason, for parsing.
    pub const ALL: [Reason; 10] = [
        Reason::InvalidJob,
        Reason::DoesNotFit,
        Reason::BoardFault,
        Reason::Cancelled,
        Reason::LeaseExpired,
        Reason::TimeCap,
        Reason::Unsupported,
        Reason::Interrupted,
        Reason::LimitExceeded,
        Reason::CrashedService,
    ];

    /// The reason as it is written on the wire and in the store.
    pub fn as_str(self) -> &'static str {
        match self {
            Reason::InvalidJob => "invalid_job",
            Reason::DoesNotFit => "does_not_fit",
            Reason::BoardFault => "board_fault",
            Reason::Cancelled => "cancelled",
            Reason::LeaseExpired => "lease_expired",
            Reason::TimeCap => "time_cap",
            Reason::Unsupported => "unsupported",
            Reason::Interrupted => "interrupted",
            Reason::LimitExceeded => "limit_exceeded",
            Reason::CrashedService => "crashed_service",
        }
    }

    /// The reason written as [`Reason::as_str`] writes it.
    pub fn parse(text: &str) -> Option<Reason> {
        Reason::ALL.into_iter().find(|r| r.as_str() == text)
    }
}

impl std::fmt::Display for Reason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What kind of refusal an [`ApiError`] is; HTTP answers map each to one status code.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// The job spec (or its live settings) is invalid; `field` names the first bad field.
    InvalidJob,
    /// The service does not run the requested target.
    WrongTarget,
    /// The request could not be read (undecodable body, unknown query value or request).
    BadRequest,
    /// No token, or an unknown one.
    Unauthorized,
    /// The caller's role does not allow the request.
    Forbidden,
    /// No such job (also for another user's job), admin action or route.
    NotFound,
    /// The route does not take the request's method.
    MethodNotAllowed,
    /// The job has already ended.
    AlreadyEnded,
    /// The job has not completed, so it has no result.
    NotCompleted,
    /// The submission's idempotency key was used before with another job.
    IdempotencyConflict,
    /// The job is not a live job that is queued or running.
    NotLive,
    /// A quota of the owner would be exceeded; `field` names the quota.
    QuotaExceeded,
    /// The request body is too large.
    TooLarge,
    /// The service takes no new jobs until an admin resumes it.
    Draining,
    /// The request took too long.
    Timeout,
    /// The job does not fit the board (`POST /v1/map`); `field` names the population that
    /// does not, where one does not.
    DoesNotFit,
    /// The service failed to do what it should have.
    Internal,
}

impl ErrorCode {
    /// The code as it is written on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            ErrorCode::InvalidJob => "invalid_job",
            ErrorCode::WrongTarget => "wrong_target",
            ErrorCode::BadRequest => "bad_request",
            ErrorCode::Unauthorized => "unauthorized",
            ErrorCode::Forbidden => "forbidden",
            ErrorCode::NotFound => "not_found",
            ErrorCode::MethodNotAllowed => "method_not_allowed",
            ErrorCode::AlreadyEnded => "already_ended",
            ErrorCode::NotCompleted => "not_completed",
            ErrorCode::IdempotencyConflict => "idempotency_conflict",
            ErrorCode::NotLive => "not_live",
            ErrorCode::QuotaExceeded => "quota_exceeded",
            ErrorCode::TooLarge => "too_large",
            ErrorCode::Draining => "draining",
            ErrorCode::Timeout => "timeout",
            ErrorCode::DoesNotFit => "does_not_fit",
            ErrorCode::Internal => "internal",
        }
    }

    /// The HTTP status code of a refusal with this code.
    pub fn http_status(self) -> u16 {
        match self {
            ErrorCode::InvalidJob | ErrorCode::WrongTarget | ErrorCode::BadRequest => 400,
            ErrorCode::Unauthorized => 401,
            ErrorCode::Forbidden => 403,
            ErrorCode::NotFound => 404,
            ErrorCode::MethodNotAllowed => 405,
            ErrorCode::Timeout => 408,
            ErrorCode::AlreadyEnded | ErrorCode::NotCompleted | ErrorCode::NotLive | ErrorCode::IdempotencyConflict => {
                409
            }
            ErrorCode::TooLarge => 413,
            ErrorCode::DoesNotFit => 422,
            ErrorCode::QuotaExceeded => 429,
            ErrorCode::Internal => 500,
            ErrorCode::Draining => 503,
        }
    }
}

impl std::fmt::Display for ErrorCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl PartialEq<str> for ErrorCode {
    fn eq(&self, other: &str) -> bool {
        self.as_str() == other
    }
}

impl PartialEq<&str> for ErrorCode {
    fn eq(&self, other: &&str) -> bool {
        self.as_str() == *other
    }
}

/// An error of the service API: a code, a message and, for a bad spec, the field path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ApiError {
    /// What kind of refusal this is.
    pub code: ErrorCode,
    /// Human-readable explanation.
    pub message: String,
    /// For `invalid_job`, the path of the bad field (e.g. `network.populations[2].size`); for
    /// `quota_exceeded`, the quota.
    #[serde(default)]
    pub field: Option<String>,
}

impl ApiError {
    /// A refusal that concerns no particular field.
    pub fn new(code: ErrorCode, message: impl Into<String>) -> ApiError {
        ApiError { code, message: message.into(), field: None }
    }

    /// A request body that does not decode: `bad_request`, with the path of the field where
    /// decoding failed.
    pub fn undecodable(error: &crate::codec::CodecError) -> ApiError {
        ApiError { code: ErrorCode::BadRequest, message: error.to_string(), field: error.path().map(String::from) }
    }
}

/// What an admin can do to a service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AdminAction {
    /// Just look.
    State,
    /// Workers take no new jobs.
    Pause,
    /// Undo pause and drain.
    Resume,
    /// Refuse new submissions; what is queued still runs.
    Drain,
    /// Take the board out of service by hand.
    Quarantine,
    /// Put a quarantined board back in service.
    Release,
}

impl AdminAction {
    /// Every action, in the order the CLI lists them.
    pub const ALL: [AdminAction; 6] = [
        AdminAction::State,
        AdminAction::Pause,
        AdminAction::Resume,
        AdminAction::Drain,
        AdminAction::Quarantine,
        AdminAction::Release,
    ];

    /// The action's name in URLs and zenoh keys.
    pub fn name(self) -> &'static str {
        match self {
            AdminAction::State => "state",
            AdminAction::Pause => "pause",
            AdminAction::Resume => "resume",
            AdminAction::Drain => "drain",
            AdminAction::Quarantine => "quarantine",
            AdminAction::Release => "release",
        }
    }

    /// The action named `text`, if any.
    pub fn parse(text: &str) -> Option<AdminAction> {
        AdminAction::ALL.into_iter().find(|a| a.name() == text)
    }
}

/// The operator's view of a service: whether its queue runs, takes submissions, and whether the
/// board is quarantined after repeated faults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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

/// What `GET /v1/board` says of a service: what it runs, its chip's limits, its queue and its
/// admin state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ServiceDescription {
    /// The service's name, e.g. `s2-gateway`.
    pub service: String,
    /// The submission targets it accepts.
    pub targets: Vec<Target>,
    /// The SpiNNaker2 chip a board job is mapped onto.
    pub chip: ChipLimits,
    /// Jobs waiting for a worker.
    pub queued: usize,
    /// Jobs being mapped, loaded, run or read back.
    pub running: usize,
    /// Each worker's runner.
    pub runners: Vec<RunnerDescription>,
    /// Whether the queue runs, takes submissions, and whether the board is quarantined.
    pub admin: AdminState,
}

/// What `GET /v1/lab` (and each event of `GET /v1/lab/events`) says: the service and its board,
/// the board's last hour, the queue as the caller may see it, and the board's recent faults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct LabView {
    /// When the view was taken, in milliseconds since the Unix epoch.
    pub at_ms: u64,
    /// The service: its runners and board, queue counts and admin state.
    pub service: ServiceDescription,
    /// The board's busy share (0 to 1) in each minute of the last hour, oldest first; empty for
    /// a service without a board.
    pub utilisation: Vec<f64>,
    /// The first queued jobs of each runner's queue, in the order they will start.
    pub queue: Vec<QueueEntry>,
    /// The board's last faults since the service started, newest first.
    pub faults: Vec<BoardFault>,
    /// Every service of the lab (those sharing this one's job store, itself included) heard
    /// from in the last hour, by name.
    #[serde(default)]
    pub members: Vec<LabMember>,
}

/// One service of the lab, as the job store the lab's services share knows it (each tells it
/// its state every second).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct LabMember {
    /// Its name in the lab (unique among the services alive), e.g. `board-1`.
    pub name: String,
    /// The program, `s2-gateway` or `s2-sim`.
    pub service: String,
    /// Its board, as it describes it; absent for a simulation service.
    #[serde(default)]
    pub board: Option<String>,
    /// Its board's chips (1, 4 or 48); absent for a simulation service.
    #[serde(default)]
    pub chips: Option<u32>,
    /// The submission targets its workers take.
    pub serves: Vec<Target>,
    /// What it does now; `silent` once it has not been heard from for [`MEMBER_SILENT_MS`].
    pub state: MemberState,
    /// Its jobs being mapped, loaded, run or read back.
    pub running: u32,
    /// How long ago it was last heard from, in milliseconds.
    pub seen_ms_ago: u64,
}

/// A service silent this long is taken as gone: the jobs it was running are retried by the
/// lab's other services, and its name is free.
pub const MEMBER_SILENT_MS: u64 = 5000;

/// What a lab member does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum MemberState {
    /// Waiting for jobs.
    Idle,
    /// Running jobs.
    Running,
    /// Its workers take no new jobs.
    Paused,
    /// It refuses new submissions.
    Draining,
    /// Its board takes no jobs.
    Quarantined,
    /// Not heard from for [`MEMBER_SILENT_MS`]: stopped, killed, or cut off.
    Silent,
}

impl MemberState {
    /// The state as stored and written on the wire.
    pub fn name(self) -> &'static str {
        match self {
            MemberState::Idle => "idle",
            MemberState::Running => "running",
            MemberState::Paused => "paused",
            MemberState::Draining => "draining",
            MemberState::Quarantined => "quarantined",
            MemberState::Silent => "silent",
        }
    }

    /// The state of its stored name.
    pub fn parse(text: &str) -> Option<MemberState> {
        [
            MemberState::Idle,
            MemberState::Running,
            MemberState::Paused,
            MemberState::Draining,
            MemberState::Quarantined,
            MemberState::Silent,
        ]
        .into_iter()
        .find(|s| s.name() == text)
    }
}

/// Most queued jobs of one runner that a [`LabView`] lists.
pub const LAB_QUEUE_ENTRIES: usize = 100;

/// Most board faults that a [`LabView`] lists.
pub const LAB_FAULTS: usize = 20;

/// One queued job as the lab shows it: another user's job is only a place in the queue.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct QueueEntry {
    /// The runner whose queue it waits in: `board` or `sim`.
    pub runner: Target,
    /// Its place in that queue (1 = next).
    pub position: u32,
    /// Whether the caller owns it.
    pub mine: bool,
    /// The job's id: the caller's own jobs (every job for an admin).
    pub id: Option<String>,
    /// The job's owner: likewise.
    pub owner: Option<String>,
    /// Its priority.
    pub priority: i32,
    /// Whether it is a live job (live jobs go first).
    pub live: bool,
    /// Estimated wait in milliseconds before it starts, from recent run times.
    pub eta_ms: Option<u64>,
}

/// One owner's use of a service, as an admin sees it (`GET /v1/admin/usage`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct OwnerUsage {
    /// The owner.
    pub owner: String,
    /// Board milliseconds over the last hour (weighted by the share of a packed chip run).
    pub board_ms_hour: u64,
    /// Board milliseconds over the last 24 hours.
    pub board_ms_day: u64,
    /// Jobs of the owner waiting in the queue now.
    pub queued: u32,
}

/// A board run that ended in a fault.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct BoardFault {
    /// When, in milliseconds since the Unix epoch.
    pub at_ms: u64,
    /// The board's error.
    pub message: String,
}

/// The chip's resources that bound a mapped network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ChipLimits {
    /// Processing elements on the chip.
    pub pes: u32,
    /// Processing elements a job may use (the rest serve the chip).
    pub user_pes: u32,
    /// SRAM of one processing element, in bytes.
    pub sram_bytes_per_pe: u32,
}

/// One worker's runner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RunnerDescription {
    /// Where it runs jobs: `board` or `sim`.
    pub runs: Target,
    /// The submission targets it takes.
    pub takes: Vec<Target>,
    /// A board runner's board; `null` for the CPU twin.
    pub status: Option<BoardStatus>,
}

/// A board runner's board.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct BoardStatus {
    /// The board's transceiver address, e.g. `127.0.0.1:17893`.
    pub board: String,
    /// Whether a job is on the board.
    pub state: BoardActivity,
    /// Processing elements the job on the board holds.
    pub pes_in_use: u32,
    /// Chips on the board (1, 4 or 48).
    pub chips: u32,
    /// Processing elements of the whole board a job may use (`chips` × the chip's `user_pes`).
    pub user_pes: u32,
}

/// Whether a job is on a board.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum BoardActivity {
    /// No job holds the board.
    Idle,
    /// A job is on the board.
    Running,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_read_back_as_written_and_a_bad_board_name_is_refused() {
        for text in ["board", "sim", "any", "board:board-a", "board:B_2"] {
            let target: Target = text.parse().unwrap();
            assert_eq!(target.to_string(), text);
            let json = serde_json::to_string(&target).unwrap();
            assert_eq!(serde_json::from_str::<Target>(&json).unwrap(), target);
            let bytes = postcard::to_allocvec(&target).unwrap();
            assert_eq!(postcard::from_bytes::<Target>(&bytes).unwrap(), target);
        }
        assert!("board:board-a".parse::<Target>().unwrap().is_board());
        for bad in ["", "boards", "board:", "board:a b", "board:é", &format!("board:{}", "x".repeat(33))] {
            let refusal = bad.parse::<Target>().unwrap_err();
            assert!(refusal.contains("not a target"), "{refusal}");
            assert!(serde_json::from_str::<Target>(&format!("{bad:?}")).is_err());
        }
    }
}
