//! The durable job store, so a job is on disk before its submission is answered and every stored
//! spike batch survives a crash: SQLite in WAL mode with full synchronisation (embedded, the
//! default for a one-host lab), or PostgreSQL (one store a lab's services share). Both run the
//! same statements (`sql.rs`) and pass the same tests (`tests/integration/store_backends.rs`).

use crate::limits::JobLimits;
use s2_proto::codec::PayloadEncoding;
use s2_proto::service::{JobState, JobStatus, Reason, Target, Transition};
use s2_proto::{codec, Job, RunResult};
use sql::{args, Connection, Session};
use std::path::Path;
use std::sync::Mutex;
use std::time::{SystemTime, UNIX_EPOCH};

mod batches;
pub use batches::EncodedBatch;
mod lab;
pub use lab::NewMember;
mod retention;
mod schema;
mod sql;
mod usage;

/// Why the store could not answer.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// SQLite refused a statement.
    #[error("job store: {0}")]
    Sql(#[from] rusqlite::Error),
    /// PostgreSQL refused a statement or the connection.
    #[error("job store (PostgreSQL): {}", postgres_error(.0))]
    Postgres(#[from] postgres::Error),
    /// The store's schema could not be brought to this release's version (or is newer).
    #[error("job store schema: {0}")]
    Schema(#[from] rusqlite_migration::Error),
    /// Another service of the lab holds the name this one joins (or held) it under.
    #[error("another service of the lab is named {name:?} (heard from {seen_ms_ago} ms ago): give each service its own name")]
    NameTaken {
        /// The name.
        name: String,
        /// How long ago the holder was heard from.
        seen_ms_ago: u64,
    },
    /// A service's name in the lab breaks the rule of names.
    #[error("{0}")]
    BadName(String),
    /// A job of this id is stored already.
    #[error("job store: a job {0:?} exists already")]
    DuplicateId(String),
    /// The owner submitted a job with this idempotency key already (at the same moment).
    #[error("job store: a job of idempotency key {0:?} exists already")]
    DuplicateKey(String),
    /// The store's schema is of a newer release than this one.
    #[error("job store schema: the store is at version {found}, this release knows versions up to {known}")]
    NewerSchema {
        /// The store's version.
        found: i64,
        /// The newest this release knows.
        known: usize,
    },
    /// The store's folder could not be made.
    #[error("job store: cannot create {path}: {error}")]
    Create {
        /// The folder.
        path: String,
        /// What the file system said.
        error: std::io::Error,
    },
    /// A stored record does not decode (the text says which).
    #[error("job store holds an undecodable record: {0}")]
    Corrupt(String),
}

impl StoreError {
    /// The statement would have stored a second row of a unique key.
    fn is_unique_violation(&self) -> bool {
        match self {
            StoreError::Sql(rusqlite::Error::SqliteFailure(error, _)) => {
                error.extended_code == rusqlite::ffi::SQLITE_CONSTRAINT_UNIQUE
            }
            StoreError::Postgres(error) => error.code() == Some(&postgres::error::SqlState::UNIQUE_VIOLATION),
            _ => false,
        }
    }
}

/// PostgreSQL's error with the server's own message, which `Display` alone leaves out.
fn postgres_error(error: &postgres::Error) -> String {
    match error.as_db_error() {
        Some(db) => format!("{error}: {}", db.message()),
        None => match std::error::Error::source(error) {
            Some(cause) => format!("{error}: {cause}"),
            None => error.to_string(),
        },
    }
}

/// A live job's settings as stored.
fn live_settings(id: &str, bytes: &[u8]) -> Result<s2_proto::live::Live, StoreError> {
    codec::from_postcard(bytes).map_err(|e| StoreError::Corrupt(format!("job {id}'s live settings: {e}")))
}

/// Make `path`'s folder (0700, when it is made) and the file itself (0600) the service's alone.
fn private(path: &Path) -> Result<(), StoreError> {
    use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt, PermissionsExt};
    let failed = |at: &Path| {
        let at = at.display().to_string();
        move |error| StoreError::Create { path: at, error }
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::DirBuilder::new().recursive(true).mode(0o700).create(dir).map_err(failed(dir))?;
        let mode = std::fs::metadata(dir).map_err(failed(dir))?.permissions().mode();
        if mode & 0o077 != 0 {
            tracing::warn!(dir = %dir.display(), mode = format!("{:o}", mode & 0o777), "the job store's folder is open to other users; 0700 keeps their jobs private");
        }
    }
    std::fs::OpenOptions::new().create(true).append(true).mode(0o600).open(path).map_err(failed(path))?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o600)).map_err(failed(path))?;
    Ok(())
}

/// PostgreSQL's client blocks on a runtime of its own, which tokio refuses on a thread of a
/// runtime (a zenoh callback's, an async `main`'s): there, `work` first leaves the runtime's
/// context.
fn outside_runtime<T>(work: impl FnOnce() -> T) -> T {
    use tokio::runtime::{Handle, RuntimeFlavor};
    match Handle::try_current() {
        Ok(handle) if handle.runtime_flavor() == RuntimeFlavor::MultiThread => tokio::task::block_in_place(work),
        _ => work(),
    }
}

/// Milliseconds since the Unix epoch, as the store records times.
pub fn now_ms() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_millis() as u64)
}

/// The job store; one connection, shared by the service's threads.
pub struct Store {
    db: Mutex<Connection>,
    /// A PostgreSQL store's connection settings, to connect again when the server went away.
    postgres: Option<postgres::Config>,
    /// The service of the lab this store works for, once it joined.
    membership: Mutex<Option<lab::Membership>>,
}

/// A queued job as a scheduler sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct Queued {
    /// Submission order (SQLite's row id; earlier is smaller).
    pub seq: i64,
    /// The job's id.
    pub id: String,
    /// Who submitted it.
    pub owner: String,
    /// Its priority within the owner's jobs (higher goes first).
    pub priority: i32,
    /// Live jobs go before batch jobs.
    pub live: bool,
    /// Crashes of the service it ran through: a job that did runs alone, never packed with
    /// others, so that a crash it causes is charged to it alone.
    pub crashes: u32,
}

/// A job as the worker needs it.
pub struct Claimed {
    /// The job's id.
    pub id: String,
    /// The job as submitted.
    pub job: Job,
    /// Where it was submitted to run.
    pub target: Target,
    /// Runs started so far, this one included.
    pub attempts: u32,
    /// How a live job runs; `None` for a batch job.
    pub live: Option<s2_proto::live::Live>,
    /// Crashes of the service it ran through (see [`Queued::crashes`]).
    pub crashes: u32,
    /// Who submitted it.
    pub owner: String,
    /// The output limits it was submitted under.
    pub limits: JobLimits,
    /// How its zenoh publications are encoded.
    pub publication_encoding: PayloadEncoding,
}

/// A job as a service submits it.
#[derive(Debug, Clone, Copy)]
pub struct NewJob<'a> {
    /// The job's id.
    pub id: &'a str,
    /// Who submits it.
    pub owner: &'a str,
    /// Where it should run.
    pub target: Target,
    /// Its priority.
    pub priority: i32,
    /// The validated job.
    pub job: &'a Job,
    /// A live job's settings.
    pub live: Option<&'a s2_proto::live::Live>,
    /// The key the submitter gave to make a retried submission safe (a second submission of the
    /// owner's with the same key is the first one's job), and the hash of the submission.
    pub idempotency_key: Option<(&'a str, &'a str)>,
    /// The output limits it runs under.
    pub limits: &'a JobLimits,
    /// How its zenoh publications are encoded.
    pub publication_encoding: PayloadEncoding,
}

/// What a restart did with the jobs a crash of the service interrupted.
#[derive(Debug, Default, PartialEq)]
pub struct Interrupted {
    /// Jobs back in the queue, to run again from the start.
    pub requeued: Vec<String>,
    /// Jobs failed: live jobs (which cannot be rerun) and jobs running through too many crashes.
    pub failed: Vec<String>,
    /// Jobs cancelled: their cancellation was asked while they ran.
    pub cancelled: Vec<String>,
}

impl Store {
    /// Open (or create) the store at `path`; `:memory:` keeps it in memory.
    /// The store holds every user's jobs and results: its folder is made 0700 (an existing one
    /// open to others is reported, not changed: it may be shared) and its file 0600, which
    /// SQLite's WAL and shared-memory files then take as well.
    pub fn open(path: &Path) -> Result<Store, StoreError> {
        if path != Path::new(":memory:") {
            private(path)?;
        }
        let mut db = rusqlite::Connection::open(path)?;
        db.execute_batch("PRAGMA journal_mode = WAL; PRAGMA synchronous = FULL;")?;
        db.set_prepared_statement_cache_capacity(64);
        // Other connections to the file (another service of a one-host lab) take turns writing.
        db.busy_timeout(std::time::Duration::from_secs(10))?;
        schema::adopt_unversioned(&db)?;
        schema::migrations().to_latest(&mut db)?;
        Ok(Store { db: Mutex::new(Connection::Sqlite(db)), postgres: None, membership: Mutex::new(None) })
    }

    /// Connect to the PostgreSQL store at `url` (`postgresql://user@host:port/database`, or
    /// `host=/run/postgresql dbname=s2` for a unix socket), bringing its schema to this
    /// release's version (services starting together take turns). Its statements may be run
    /// from anywhere, a runtime's threads included; the store itself is dropped off them
    /// (closing the connection blocks).
    pub fn connect(url: &str) -> Result<Store, StoreError> {
        let config: postgres::Config = url.parse()?;
        let db = outside_runtime(|| Self::connect_with(&config))?;
        Ok(Store { db: Mutex::new(db), postgres: Some(config), membership: Mutex::new(None) })
    }

    fn connect_with(config: &postgres::Config) -> Result<Connection, StoreError> {
        let mut client = config.connect(postgres::NoTls)?;
        schema::migrate_postgres(&mut client)?;
        Ok(Connection::Postgres { client, prepared: Default::default(), lost: false })
    }

    /// The connection; a PostgreSQL connection that was lost is made again (the statement that
    /// met the loss failed, and its caller saw that).
    fn db(&self) -> Result<std::sync::MutexGuard<'_, Connection>, StoreError> {
        let mut db = self.db.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if let (Connection::Postgres { client, lost, .. }, Some(config)) = (&*db, &self.postgres) {
            if *lost || client.is_closed() {
                tracing::warn!("the job store's PostgreSQL connection was lost: connecting again");
                *db = Self::connect_with(config)?;
            }
        }
        Ok(db)
    }

    /// Run `work`, each statement on its own.
    fn session<T>(&self, work: impl FnOnce(&mut Session<'_, '_>) -> Result<T, StoreError>) -> Result<T, StoreError> {
        self.blocking(|| {
            let mut db = self.db()?;
            let outcome = db.session(work);
            db.note_loss(&outcome);
            outcome
        })
    }

    /// Run `work` in one transaction.
    fn transaction<T>(
        &self,
        work: impl FnOnce(&mut Session<'_, '_>) -> Result<T, StoreError>,
    ) -> Result<T, StoreError> {
        self.blocking(|| {
            let mut db = self.db()?;
            let outcome = db.transaction(work);
            db.note_loss(&outcome);
            outcome
        })
    }

    /// Run `work` on the connection, leaving a runtime's context first for PostgreSQL.
    fn blocking<T>(&self, work: impl FnOnce() -> T) -> T {
        if self.postgres.is_some() {
            outside_runtime(work)
        } else {
            work()
        }
    }

    /// For a PostgreSQL store, call `wake` whenever a service sharing the store queues a job,
    /// from a thread of its own (with its own connection) that ends once `keep` turns false
    /// (asked each second). Nothing for SQLite: its one service wakes its own workers.
    pub fn watch_queued(
        &self,
        wake: impl Fn() + Send + 'static,
        keep: impl Fn() -> bool + Send + 'static,
    ) -> Result<(), StoreError> {
        use postgres::fallible_iterator::FallibleIterator;
        let Some(config) = self.postgres.clone() else { return Ok(()) };
        let listen = move || -> Result<postgres::Client, StoreError> {
            let mut client = config.connect(postgres::NoTls)?;
            client.batch_execute(&format!("LISTEN {QUEUED_CHANNEL}"))?;
            Ok(client)
        };
        let mut client = outside_runtime(&listen)?;
        std::thread::Builder::new()
            .name("store-listen".into())
            .spawn(move || {
                while keep() {
                    let heard = client.notifications().timeout_iter(std::time::Duration::from_secs(1)).next();
                    match heard {
                        Ok(Some(_)) => wake(),
                        Ok(None) => {}
                        Err(error) => {
                            tracing::warn!(%error, "the job store's notifications stopped: listening again");
                            std::thread::sleep(std::time::Duration::from_secs(1));
                            match listen() {
                                Ok(again) => {
                                    client = again;
                                    // Jobs may have been queued meanwhile.
                                    wake();
                                }
                                Err(error) => tracing::warn!(%error, "listening to the job store"),
                            }
                        }
                    }
                }
            })
            .expect("spawn the store's listening thread");
        Ok(())
    }

    /// Record a new job as queued, under the default output limits; returns only once it is
    /// durable.
    pub fn submit(&self, id: &str, owner: &str, target: Target, priority: i32, job: &Job) -> Result<(), StoreError> {
        self.submit_new(&NewJob {
            id,
            owner,
            target,
            priority,
            job,
            live: None,
            idempotency_key: None,
            limits: &JobLimits::DEFAULT,
            publication_encoding: PayloadEncoding::Postcard,
        })
    }

    /// [`Store::submit`] with everything a service's submission says: a live job's settings,
    /// limits, the encoding of its publications, an idempotency key.
    pub fn submit_new(&self, new: &NewJob<'_>) -> Result<(), StoreError> {
        let NewJob { id, owner, target, priority, job, live, idempotency_key, limits, publication_encoding } = *new;
        let (spec, limits) = (codec::to_postcard(job), codec::to_postcard(limits));
        let live_bytes = live.map(codec::to_postcard);
        let me = self.member_name();
        let stored = self.transaction(|tx| {
            tx.execute(
                "INSERT INTO jobs (id, owner, name, target, state, steps, spec, priority, live, limits, idempotency_key, submission_hash, encoding, accepted_by)
                 VALUES (?1, ?2, ?3, ?4, 'queued', ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13)",
                args![
                    id,
                    owner,
                    &job.name,
                    &*target.name(),
                    job.run.steps,
                    &spec,
                    priority,
                    live_bytes.as_ref(),
                    &limits,
                    idempotency_key.map(|(key, _)| key),
                    idempotency_key.map(|(_, hash)| hash),
                    publication_encoding.name(),
                    me.as_ref()
                ],
            )?;
            let at = now_ms();
            tx.execute("INSERT INTO transitions (job, state, at_ms) VALUES (?1, 'submitted', ?2)", args![id, at])?;
            tx.execute("INSERT INTO transitions (job, state, at_ms) VALUES (?1, 'queued', ?2)", args![id, at])?;
            notify_queued(tx)
        });
        // The id and the owner's idempotency key are the jobs' unique keys.
        match stored {
            Err(error) if error.is_unique_violation() => match idempotency_key {
                Some((key, _)) if self.idempotent(owner, key)?.is_some() => {
                    Err(StoreError::DuplicateKey(key.to_string()))
                }
                _ => Err(StoreError::DuplicateId(id.to_string())),
            },
            stored => stored,
        }
    }

    /// The job `owner` submitted with idempotency key `key`, with the hash of its submission;
    /// `None` if none.
    pub fn idempotent(&self, owner: &str, key: &str) -> Result<Option<(String, String)>, StoreError> {
        let row = self.session(|s| {
            s.query_opt(
                "SELECT id, submission_hash FROM jobs WHERE owner = ?1 AND idempotency_key = ?2",
                args![owner, key],
            )
        })?;
        row.map(|r| Ok((r.get(0)?, r.get(1)?))).transpose()
    }

    /// Move a job to `state` (with a reason for failures and cancellations).
    pub fn transition(
        &self,
        id: &str,
        state: JobState,
        reason: Option<Reason>,
        message: Option<&str>,
    ) -> Result<(), StoreError> {
        let ended = state.is_terminal().then(now_ms);
        self.transaction(|tx| {
            tx.execute(
                "UPDATE jobs SET state = ?2, reason = COALESCE(?3, reason), message = COALESCE(?4, message),
                                 ended_ms = COALESCE(?5, ended_ms) WHERE id = ?1",
                args![id, state.name(), reason.map(Reason::as_str), message, ended],
            )?;
            tx.execute(
                "INSERT INTO transitions (job, state, at_ms) VALUES (?1, ?2, ?3)",
                args![id, state.name(), now_ms()],
            )?;
            if state == JobState::Queued {
                notify_queued(tx)?;
            }
            Ok(())
        })
    }

    /// Queued jobs whose target a worker serving `serves` may take: live jobs first, then by age.
    pub fn queued(&self, serves: &[Target]) -> Result<Vec<Queued>, StoreError> {
        // Target names are fixed identifiers, not user text.
        let targets: Vec<String> = serves.iter().map(|t| format!("'{}'", t.name())).collect();
        // A live job runs where it was submitted: its owner's inputs and lease reach that service.
        let sql = format!(
            "SELECT seq, id, owner, priority, live IS NOT NULL, crashes FROM jobs WHERE state = 'queued' AND target IN ({})
               AND (live IS NULL OR accepted_by IS NULL OR accepted_by = ?1)
             ORDER BY live IS NULL, seq",
            targets.join(", ")
        );
        let me = self.member_name();
        let rows = self.session(|s| s.query(&sql, args![me.as_ref()]))?;
        rows.iter()
            .map(|r| {
                Ok(Queued {
                    seq: r.get(0)?,
                    id: r.get(1)?,
                    owner: r.get(2)?,
                    priority: r.get(3)?,
                    live: r.get(4)?,
                    crashes: r.get(5)?,
                })
            })
            .collect()
    }

    /// The queued live jobs this service accepted: (id, owner, live settings).
    pub fn queued_live(&self) -> Result<Vec<(String, String, s2_proto::live::Live)>, StoreError> {
        let me = self.member_name();
        let rows = self.session(|s| {
            s.query(
                "SELECT id, owner, live FROM jobs WHERE state = 'queued' AND live IS NOT NULL
                   AND (accepted_by IS NULL OR accepted_by = ?1)",
                args![me.as_ref()],
            )
        })?;
        rows.iter()
            .map(|r| {
                let id: String = r.get(0)?;
                let live = live_settings(&id, &r.get::<Vec<u8>>(2)?)?;
                Ok((id, r.get(1)?, live))
            })
            .collect()
    }

    /// Take queued job `id`, marking it as started; `None` if it is no longer queued, or if
    /// another service of a shared store is taking it at this moment.
    pub fn claim_id(&self, id: &str, first_state: JobState) -> Result<Option<Claimed>, StoreError> {
        let me = self.member_name();
        let row = self.transaction(|tx| {
            // The standard job-queue claim where several services share the store: a row another
            // claim holds is skipped, not waited for. SQLite's one writer needs no lock.
            let lock = if tx.postgres() { " FOR UPDATE SKIP LOCKED" } else { "" };
            let row = tx.query_opt(
                &format!(
                    "SELECT spec, target, attempts, live, owner, limits, crashes, encoding FROM jobs
                     WHERE id = ?1 AND state = 'queued'{lock}"
                ),
                args![id],
            )?;
            if row.is_some() {
                tx.execute(
                    "UPDATE jobs SET state = ?2, attempts = attempts + 1, claimed_by = ?3 WHERE id = ?1",
                    args![id, first_state.name(), me.as_ref()],
                )?;
                tx.execute(
                    "INSERT INTO transitions (job, state, at_ms) VALUES (?1, ?2, ?3)",
                    args![id, first_state.name(), now_ms()],
                )?;
            }
            Ok(row)
        })?;
        let Some(mut row) = row else { return Ok(None) };
        let spec = row.take_blob(0)?;
        let job = codec::from_postcard(&spec).map_err(|e| StoreError::Corrupt(format!("job {id}: {e}")))?;
        let attempts: u32 = row.get(2)?;
        let live = row.get::<Option<Vec<u8>>>(3)?.map(|bytes| live_settings(id, &bytes)).transpose()?;
        // Jobs submitted before limits existed run under the defaults.
        let limits = match row.get::<Option<Vec<u8>>>(5)? {
            Some(bytes) => {
                codec::from_postcard(&bytes).map_err(|e| StoreError::Corrupt(format!("job {id}'s limits: {e}")))?
            }
            None => JobLimits::DEFAULT,
        };
        Ok(Some(Claimed {
            id: id.to_string(),
            job,
            target: parse_target(&row.get::<String>(1)?)?,
            attempts: attempts + 1,
            live,
            crashes: row.get(6)?,
            owner: row.get(4)?,
            limits,
            publication_encoding: parse_encoding(&row.get::<String>(7)?)?,
        }))
    }

    /// The share of the board job `id`'s current attempt holds (its PEs over those of every
    /// job in its chip run; 1 alone): board time is billed by it, so jobs packed into one run
    /// share its time in proportion to their PE-seconds.
    pub fn set_share(&self, id: &str, share: f64) -> Result<(), StoreError> {
        self.session(|s| {
            s.execute(
                "UPDATE transitions SET share = ?2 WHERE rowid =
                     (SELECT MAX(rowid) FROM transitions WHERE job = ?1 AND state = 'mapping')",
                args![id, share.clamp(0.0, 1.0)],
            )
        })?;
        Ok(())
    }

    /// The spec of job `id` while it is queued (a worker looking for jobs to pack with the one
    /// it claimed reads it without claiming it).
    pub fn queued_spec(&self, id: &str) -> Result<Option<Job>, StoreError> {
        self.spec_of(id, true)
    }

    /// The spec of job `id`, whatever its state.
    pub fn spec(&self, id: &str) -> Result<Option<Job>, StoreError> {
        self.spec_of(id, false)
    }

    fn spec_of(&self, id: &str, queued_only: bool) -> Result<Option<Job>, StoreError> {
        let row = self.session(|s| {
            s.query_opt("SELECT spec FROM jobs WHERE id = ?1 AND (?2 = 0 OR state = 'queued')", args![id, queued_only])
        })?;
        row.map(|mut row| {
            let spec = row.take_blob(0)?;
            codec::from_postcard(&spec).map_err(|e| StoreError::Corrupt(format!("job {id}: {e}")))
        })
        .transpose()
    }

    /// Record where a job runs (an `any` job learns its runner).
    pub fn set_runs_on(&self, id: &str, target: Target) -> Result<(), StoreError> {
        self.session(|s| s.execute("UPDATE jobs SET runs_on = ?2 WHERE id = ?1", args![id, &*target.name()]))?;
        Ok(())
    }

    /// Mark the job completed with `result`, and `why` when it ended before its last step (a
    /// live job whose lease expired): one transaction, so that no reader sees it completed
    /// without its reason. Without `why`, the reason of an earlier attempt stays. Its spikes
    /// are stored once, as the job's batches (they came as it ran); the results table keeps
    /// the rest under its content hash.
    pub fn complete(&self, id: &str, mut result: RunResult, why: Option<(Reason, &str)>) -> Result<String, StoreError> {
        result.batches.clear();
        let bytes = codec::to_postcard(&result);
        let hash = format!("{:016x}", content_hash(&bytes));
        let (reason, message) = why.map(|(reason, message)| (reason.as_str(), message)).unzip();
        self.transaction(|tx| {
            tx.execute(
                "INSERT INTO results (hash, data) VALUES (?1, ?2) ON CONFLICT DO NOTHING",
                args![&hash, &bytes],
            )?;
            tx.execute(
                "UPDATE jobs SET state = 'completed', result_hash = ?2, ended_ms = ?3, \
                 reason = COALESCE(?4, reason), message = COALESCE(?5, message) \
                 WHERE id = ?1",
                args![id, &hash, now_ms(), reason, message],
            )?;
            tx.execute("INSERT INTO transitions (job, state, at_ms) VALUES (?1, 'completed', ?2)", args![id, now_ms()])
        })?;
        Ok(hash)
    }

    /// A completed job's result.
    pub fn result(&self, id: &str) -> Result<Option<RunResult>, StoreError> {
        let Some(mut result) = self.result_record(id)? else { return Ok(None) };
        if result.batches.is_empty() {
            result.batches = self.batches_from(id, 0)?;
        }
        Ok(Some(result))
    }

    /// A completed job's result without its batches, which are read apart (a page at a time:
    /// [`Store::batches_page`]) — but for a result stored before spikes were kept once, which
    /// holds its batches itself.
    pub fn result_record(&self, id: &str) -> Result<Option<RunResult>, StoreError> {
        let row = self.session(|s| {
            s.query_opt("SELECT r.data FROM jobs j JOIN results r ON r.hash = j.result_hash WHERE j.id = ?1", args![id])
        })?;
        let Some(mut row) = row else { return Ok(None) };
        let result = codec::from_postcard(&row.take_blob(0)?)
            .map_err(|e| StoreError::Corrupt(format!("result of {id}: {e}")))?;
        Ok(Some(result))
    }

    /// The stored bytes of a completed job's result record ([`Store::result_record`]), read
    /// without reading the record.
    pub fn result_record_bytes(&self, id: &str) -> Result<Option<u64>, StoreError> {
        let row = self.session(|s| {
            s.query_opt(
                "SELECT LENGTH(r.data) FROM jobs j JOIN results r ON r.hash = j.result_hash WHERE j.id = ?1",
                args![id],
            )
        })?;
        row.map(|r| r.get(0)).transpose()
    }

    /// A job's state, or `None` for an unknown id.
    pub fn state(&self, id: &str) -> Result<Option<JobState>, StoreError> {
        let row = self.session(|s| s.query_opt("SELECT state FROM jobs WHERE id = ?1", args![id]))?;
        row.map(|r| parse_state(&r.get::<String>(0)?)).transpose()
    }

    /// How many jobs are in each state (owner-filtered when given), in one query.
    pub fn counts(&self, owner: Option<&str>) -> Result<std::collections::HashMap<JobState, usize>, StoreError> {
        let rows = self.session(|s| {
            s.query(
                "SELECT state, COUNT(*) FROM jobs WHERE (CAST(?1 AS TEXT) IS NULL OR owner = ?1) GROUP BY state",
                args![owner],
            )
        })?;
        rows.iter().map(|r| Ok((parse_state(&r.get::<String>(0)?)?, r.get(1)?))).collect()
    }

    /// A job's status, or `None` for an unknown id.
    pub fn status(&self, id: &str) -> Result<Option<JobStatus>, StoreError> {
        Ok(self.list(Some(id), None, None)?.pop())
    }

    /// Jobs, oldest first, optionally filtered by id, owner and state.
    pub fn list(
        &self,
        id: Option<&str>,
        owner: Option<&str>,
        state: Option<JobState>,
    ) -> Result<Vec<JobStatus>, StoreError> {
        // One job by its id through the id's index; `?1 IS NULL OR id = ?1` would scan them all.
        let filter = match id {
            Some(_) => "id = ?1",
            None => "CAST(?1 AS TEXT) IS NULL",
        };
        let sql = format!(
            "SELECT id, owner, name, target, runs_on, state, reason, message, attempts, steps,
                    (SELECT COUNT(*) FROM batches b WHERE b.job = jobs.id), priority, pinned, encoding, claimed_by
             FROM jobs WHERE {filter} AND (CAST(?2 AS TEXT) IS NULL OR owner = ?2)
                   AND (CAST(?3 AS TEXT) IS NULL OR state = ?3)
             ORDER BY seq"
        );
        self.session(|s| {
            let rows = s.query(&sql, args![id, owner, state.map(s2_proto::service::JobState::name)])?;
            rows.iter()
                .map(|r| {
                    let id: String = r.get(0)?;
                    let history = s
                        .query("SELECT state, at_ms FROM transitions WHERE job = ?1 ORDER BY rowid", args![&id])?
                        .iter()
                        .map(|t| Ok(Transition { state: parse_state(&t.get::<String>(0)?)?, at_ms: t.get(1)? }))
                        .collect::<Result<Vec<_>, StoreError>>()?;
                    Ok(JobStatus {
                        live: None,
                        id,
                        owner: r.get(1)?,
                        name: r.get(2)?,
                        target: parse_target(&r.get::<String>(3)?)?,
                        runs_on: r.get::<Option<String>>(4)?.as_deref().map(parse_target).transpose()?,
                        ran_by: r.get(14)?,
                        state: parse_state(&r.get::<String>(5)?)?,
                        priority: r.get(11)?,
                        reason: r
                            .get::<Option<String>>(6)?
                            .map(|r| Reason::parse(&r).ok_or_else(|| StoreError::Corrupt(format!("reason {r:?}"))))
                            .transpose()?,
                        message: r.get(7)?,
                        attempts: r.get(8)?,
                        steps: r.get(9)?,
                        batches: r.get(10)?,
                        queue_position: None,
                        eta_ms: None,
                        pinned: r.get(12)?,
                        publication_encoding: parse_encoding(&r.get::<String>(13)?)?,
                        history,
                    })
                })
                .collect()
        })
    }
}

/// Wake the services that share a PostgreSQL store: a job is queued (sent when the transaction
/// commits, see [`Store::wait_for_work`]). SQLite's services are woken in-process.
fn notify_queued(tx: &mut Session<'_, '_>) -> Result<(), StoreError> {
    if tx.postgres() {
        tx.execute(&format!("NOTIFY {QUEUED_CHANNEL}"), &[])?;
    }
    Ok(())
}

/// The PostgreSQL notification channel of queued jobs.
const QUEUED_CHANNEL: &str = "s2_queued";

fn parse_state(text: &str) -> Result<JobState, StoreError> {
    JobState::parse(text).ok_or_else(|| StoreError::Corrupt(format!("state {text:?}")))
}

fn parse_encoding(text: &str) -> Result<PayloadEncoding, StoreError> {
    PayloadEncoding::parse(text).ok_or_else(|| StoreError::Corrupt(format!("publication encoding {text:?}")))
}

fn parse_target(text: &str) -> Result<Target, StoreError> {
    Target::parse(text).ok_or_else(|| StoreError::Corrupt(format!("target {text:?}")))
}

/// FNV-1a over the postcard bytes: results are addressed by content.
fn content_hash(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_job_ends_completed_with_its_reason_in_one_write_and_keeps_an_earlier_attempts_without_one() {
        let store = Store::open(&schema::tests::scratch("complete")).unwrap();
        let job = codec::job_from_json(include_str!("../../../../examples/self_exciting.json")).unwrap();
        let valid = s2_proto::validate_owned(job.clone(), &s2_proto::Limits::default()).unwrap();
        let result = s2_engine::run(&mut s2_engine::FastEngine::new(&valid), &job);
        let reason_of = |id: &str| {
            let status = store.status(id).unwrap().unwrap();
            (status.state, status.reason, status.message)
        };
        store.submit("live", "ann", Target::Sim, 0, &job).unwrap();
        store.complete("live", result.clone(), Some((Reason::LeaseExpired, "silent"))).unwrap();
        assert_eq!(reason_of("live"), (JobState::Completed, Some(Reason::LeaseExpired), Some("silent".into())));
        store.submit("retried", "ann", Target::Sim, 0, &job).unwrap();
        store.transition("retried", JobState::Queued, Some(Reason::BoardFault), Some("no answer")).unwrap();
        store.complete("retried", result, None).unwrap();
        assert_eq!(reason_of("retried"), (JobState::Completed, Some(Reason::BoardFault), Some("no answer".into())));
    }
}
