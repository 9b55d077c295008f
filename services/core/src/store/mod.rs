//! The durable job store: SQLite in WAL mode with full synchronisation, so a job is on disk
//! before its submission is answered, and every stored spike batch survives a crash.

use crate::limits::JobLimits;
use rusqlite::{params, Connection, OptionalExtension};
use s2_proto::service::{JobState, JobStatus, Reason, Target, Transition};
use s2_proto::zenoh_api::PayloadEncoding;
use s2_proto::{codec, Job, RunResult};
use std::path::Path;
use std::sync::Mutex;
use std::time::{SystemTime, UNIX_EPOCH};

mod batches;
pub use batches::EncodedBatch;
mod retention;
mod schema;
mod usage;

/// Why the store could not answer.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// SQLite refused a statement.
    #[error("job store: {0}")]
    Sql(#[from] rusqlite::Error),
    /// The store's schema could not be brought to this release's version (or is newer).
    #[error("job store schema: {0}")]
    Schema(#[from] rusqlite_migration::Error),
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

/// A live job's settings as stored, and its lease key (a job stored before lease keys has its
/// id for one).
fn live_settings(id: &str, bytes: &[u8], lease: Option<String>) -> Result<(s2_proto::live::Live, String), StoreError> {
    let live =
        codec::from_postcard(bytes).map_err(|e| StoreError::Corrupt(format!("job {id}'s live settings: {e}")))?;
    Ok((live, lease.unwrap_or_else(|| id.to_string())))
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

/// Milliseconds since the Unix epoch, as the store records times.
pub fn now_ms() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_millis() as u64)
}

/// The job store; one connection, shared by the service's threads.
pub struct Store {
    db: Mutex<Connection>,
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
    /// How a live job runs and the key of its lease; `None` for a batch job.
    pub live: Option<(s2_proto::live::Live, String)>,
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
    /// A live job's settings and the key of its lease.
    pub live: Option<(&'a s2_proto::live::Live, &'a str)>,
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
        let mut db = Connection::open(path)?;
        db.execute_batch("PRAGMA journal_mode = WAL; PRAGMA synchronous = FULL;")?;
        schema::adopt_unversioned(&db)?;
        schema::migrations().to_latest(&mut db)?;
        Ok(Store { db: Mutex::new(db) })
    }

    fn db(&self) -> std::sync::MutexGuard<'_, Connection> {
        self.db.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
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
            limits: &JobLimits::DEFAULT,
            publication_encoding: PayloadEncoding::Postcard,
        })
    }

    /// [`Store::submit`] with everything a service's submission says: a live job's settings
    /// and lease key, limits, the encoding of its publications.
    pub fn submit_new(&self, new: &NewJob<'_>) -> Result<(), StoreError> {
        let NewJob { id, owner, target, priority, job, live, limits, publication_encoding } = *new;
        let mut db = self.db();
        let tx = db.transaction()?;
        tx.execute(
            "INSERT INTO jobs (id, owner, name, target, state, steps, spec, priority, live, limits, lease, encoding)
             VALUES (?1, ?2, ?3, ?4, 'queued', ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
            params![
                id,
                owner,
                job.name,
                target.name(),
                job.run.steps,
                codec::to_postcard(job),
                priority,
                live.map(|(live, _)| codec::to_postcard(live)),
                codec::to_postcard(limits),
                live.map(|(_, lease)| lease),
                publication_encoding.name()
            ],
        )?;
        let at = now_ms() as i64;
        tx.execute("INSERT INTO transitions (job, state, at_ms) VALUES (?1, 'submitted', ?2)", params![id, at])?;
        tx.execute("INSERT INTO transitions (job, state, at_ms) VALUES (?1, 'queued', ?2)", params![id, at])?;
        tx.commit()?;
        Ok(())
    }

    /// Move a job to `state` (with a reason for failures and cancellations).
    pub fn transition(
        &self,
        id: &str,
        state: JobState,
        reason: Option<Reason>,
        message: Option<&str>,
    ) -> Result<(), StoreError> {
        let mut db = self.db();
        let tx = db.transaction()?;
        let ended = state.is_terminal().then(|| now_ms() as i64);
        tx.execute(
            "UPDATE jobs SET state = ?2, reason = COALESCE(?3, reason), message = COALESCE(?4, message),
                             ended_ms = COALESCE(?5, ended_ms) WHERE id = ?1",
            params![id, state.name(), reason.map(Reason::as_str), message, ended],
        )?;
        tx.execute(
            "INSERT INTO transitions (job, state, at_ms) VALUES (?1, ?2, ?3)",
            params![id, state.name(), now_ms() as i64],
        )?;
        tx.commit()?;
        Ok(())
    }

    /// Queued jobs whose target a worker serving `serves` may take: live jobs first, then by age.
    pub fn queued(&self, serves: &[Target]) -> Result<Vec<Queued>, StoreError> {
        let db = self.db();
        // Target names are fixed identifiers, not user text.
        let targets: Vec<String> = serves.iter().map(|t| format!("'{}'", t.name())).collect();
        let mut q = db.prepare(&format!(
            "SELECT seq, id, owner, priority, live IS NOT NULL FROM jobs WHERE state = 'queued' AND target IN ({})
             ORDER BY live IS NULL, seq",
            targets.join(", ")
        ))?;
        let rows = q.query_map([], |r| {
            Ok(Queued { seq: r.get(0)?, id: r.get(1)?, owner: r.get(2)?, priority: r.get(3)?, live: r.get(4)? })
        })?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// The queued live jobs: (id, owner, live settings and lease key).
    #[allow(clippy::type_complexity)]
    pub fn queued_live(&self) -> Result<Vec<(String, String, (s2_proto::live::Live, String))>, StoreError> {
        let db = self.db();
        let mut q =
            db.prepare("SELECT id, owner, live, lease FROM jobs WHERE state = 'queued' AND live IS NOT NULL")?;
        let rows = q.query_map([], |r| {
            Ok((
                r.get::<_, String>(0)?,
                r.get::<_, String>(1)?,
                r.get::<_, Vec<u8>>(2)?,
                r.get::<_, Option<String>>(3)?,
            ))
        })?;
        rows.map(|row| {
            let (id, owner, live, lease) = row?;
            let live = live_settings(&id, &live, lease)?;
            Ok((id, owner, live))
        })
        .collect()
    }

    /// Take queued job `id`, marking it as started; `None` if it is no longer queued.
    pub fn claim_id(&self, id: &str, first_state: JobState) -> Result<Option<Claimed>, StoreError> {
        let mut db = self.db();
        let tx = db.transaction()?;
        // The job's spec, target, attempts so far, live settings, owner, limits and lease key.
        type ClaimRow = (Vec<u8>, String, u32, Option<Vec<u8>>, String, Option<Vec<u8>>, Option<String>, String);
        let row: Option<ClaimRow> = tx
            .query_row(
                "SELECT spec, target, attempts, live, owner, limits, lease, encoding FROM jobs
                 WHERE id = ?1 AND state = 'queued'",
                params![id],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?, r.get(5)?, r.get(6)?, r.get(7)?)),
            )
            .optional()?;
        let Some((spec, target, attempts, live, owner, limits, lease, encoding)) = row else { return Ok(None) };
        tx.execute(
            "UPDATE jobs SET state = ?2, attempts = attempts + 1 WHERE id = ?1",
            params![id, first_state.name()],
        )?;
        tx.execute(
            "INSERT INTO transitions (job, state, at_ms) VALUES (?1, ?2, ?3)",
            params![id, first_state.name(), now_ms() as i64],
        )?;
        tx.commit()?;
        let job = codec::from_postcard(&spec).map_err(|e| StoreError::Corrupt(format!("job {id}: {e}")))?;
        let live = live.map(|bytes| live_settings(id, &bytes, lease)).transpose()?;
        // Jobs submitted before limits existed run under the defaults.
        let limits = match limits {
            Some(bytes) => {
                codec::from_postcard(&bytes).map_err(|e| StoreError::Corrupt(format!("job {id}'s limits: {e}")))?
            }
            None => JobLimits::DEFAULT,
        };
        let target = parse_target(&target)?;
        let publication_encoding = parse_encoding(&encoding)?;
        Ok(Some(Claimed {
            id: id.to_string(),
            job,
            target,
            attempts: attempts + 1,
            live,
            owner,
            limits,
            publication_encoding,
        }))
    }

    /// The share of the board job `id`'s current attempt holds (its PEs over those of every
    /// job in its chip run; 1 alone): board time is billed by it, so jobs packed into one run
    /// share its time in proportion to their PE-seconds.
    pub fn set_share(&self, id: &str, share: f64) -> Result<(), StoreError> {
        self.db().execute(
            "UPDATE transitions SET share = ?2 WHERE rowid =
                 (SELECT MAX(rowid) FROM transitions WHERE job = ?1 AND state = 'mapping')",
            params![id, share.clamp(0.0, 1.0)],
        )?;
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
        let spec: Option<Vec<u8>> = self
            .db()
            .query_row(
                "SELECT spec FROM jobs WHERE id = ?1 AND (?2 = 0 OR state = 'queued')",
                params![id, queued_only],
                |r| r.get(0),
            )
            .optional()?;
        spec.map(|spec| codec::from_postcard(&spec).map_err(|e| StoreError::Corrupt(format!("job {id}: {e}"))))
            .transpose()
    }

    /// Record where a job runs (an `any` job learns its runner).
    pub fn set_runs_on(&self, id: &str, target: Target) -> Result<(), StoreError> {
        self.db().execute("UPDATE jobs SET runs_on = ?2 WHERE id = ?1", params![id, target.name()])?;
        Ok(())
    }

    /// Jobs interrupted by a crash go back to the queue; their partial batches are dropped so the
    /// rerun writes the same sequence from 0. A live job cannot be rerun (its robot steered it in
    /// real time): it fails with `interrupted`, its batches kept. A job that was running through
    /// `max_crashes` crashes is taken as their cause: it fails with `crashed_service`, so that
    /// it cannot take the service down again at every start.
    pub fn requeue_interrupted(&self, max_crashes: u32) -> Result<Interrupted, StoreError> {
        let mut db = self.db();
        let tx = db.transaction()?;
        const INTERRUPTED: &str = "state IN ('submitted', 'mapping', 'loading', 'running', 'reading')";
        let live: Vec<String> = {
            let mut q = tx.prepare(&format!("SELECT id FROM jobs WHERE {INTERRUPTED} AND live IS NOT NULL"))?;
            let rows = q.query_map([], |r| r.get(0))?;
            rows.collect::<Result<_, _>>()?
        };
        let at = now_ms() as i64;
        for id in &live {
            tx.execute(
                "UPDATE jobs SET state = 'failed', reason = 'interrupted', message = 'the service stopped during the live run', ended_ms = ?2 WHERE id = ?1",
                params![id, at],
            )?;
            tx.execute("INSERT INTO transitions (job, state, at_ms) VALUES (?1, 'failed', ?2)", params![id, at])?;
        }
        tx.execute(&format!("UPDATE jobs SET crashes = crashes + 1 WHERE {INTERRUPTED}"), [])?;
        let crashed: Vec<(String, u32)> = {
            let mut q = tx.prepare(&format!("SELECT id, crashes FROM jobs WHERE {INTERRUPTED} ORDER BY seq"))?;
            let rows = q.query_map([], |r| Ok((r.get(0)?, r.get(1)?)))?;
            rows.collect::<Result<_, _>>()?
        };
        let mut outcome = Interrupted { failed: live, ..Interrupted::default() };
        for (id, crashes) in crashed {
            if crashes >= max_crashes {
                let message =
                    format!("the service stopped {crashes} times while the job ran; it is taken as the cause");
                tx.execute(
                    "UPDATE jobs SET state = 'failed', reason = 'crashed_service', message = ?2, ended_ms = ?3 WHERE id = ?1",
                    params![id, message, at],
                )?;
                tx.execute("INSERT INTO transitions (job, state, at_ms) VALUES (?1, 'failed', ?2)", params![id, at])?;
                outcome.failed.push(id);
            } else {
                tx.execute("DELETE FROM batches WHERE job = ?1", params![id])?;
                tx.execute("UPDATE jobs SET state = 'queued' WHERE id = ?1", params![id])?;
                tx.execute("INSERT INTO transitions (job, state, at_ms) VALUES (?1, 'queued', ?2)", params![id, at])?;
                outcome.requeued.push(id);
            }
        }
        tx.commit()?;
        Ok(outcome)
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
        let mut db = self.db();
        let tx = db.transaction()?;
        tx.execute("INSERT OR IGNORE INTO results VALUES (?1, ?2)", params![hash, bytes])?;
        tx.execute(
            "UPDATE jobs SET state = 'completed', result_hash = ?2, ended_ms = ?3, \
             reason = COALESCE(?4, reason), message = COALESCE(?5, message) \
             WHERE id = ?1",
            params![id, hash, now_ms() as i64, reason, message],
        )?;
        tx.execute(
            "INSERT INTO transitions (job, state, at_ms) VALUES (?1, 'completed', ?2)",
            params![id, now_ms() as i64],
        )?;
        tx.commit()?;
        Ok(hash)
    }

    /// A completed job's result.
    pub fn result(&self, id: &str) -> Result<Option<RunResult>, StoreError> {
        let db = self.db();
        let bytes: Option<Vec<u8>> = db
            .query_row(
                "SELECT r.data FROM jobs j JOIN results r ON r.hash = j.result_hash WHERE j.id = ?1",
                params![id],
                |r| r.get(0),
            )
            .optional()?;
        drop(db);
        let Some(bytes) = bytes else { return Ok(None) };
        let mut result: RunResult =
            codec::from_postcard(&bytes).map_err(|e| StoreError::Corrupt(format!("result of {id}: {e}")))?;
        // Results stored before spikes were kept once hold their batches themselves.
        if result.batches.is_empty() {
            result.batches = self.batches_from(id, 0)?;
        }
        Ok(Some(result))
    }

    /// A job's state, or `None` for an unknown id.
    pub fn state(&self, id: &str) -> Result<Option<JobState>, StoreError> {
        let state: Option<String> =
            self.db().query_row("SELECT state FROM jobs WHERE id = ?1", params![id], |r| r.get(0)).optional()?;
        state.map(|s| JobState::parse(&s).ok_or_else(|| StoreError::Corrupt(format!("state {s:?}")))).transpose()
    }

    /// How many jobs are in each state (owner-filtered when given), in one query.
    pub fn counts(&self, owner: Option<&str>) -> Result<std::collections::HashMap<JobState, usize>, StoreError> {
        let db = self.db();
        let mut q = db.prepare("SELECT state, COUNT(*) FROM jobs WHERE (?1 IS NULL OR owner = ?1) GROUP BY state")?;
        let rows = q.query_map(params![owner], |r| Ok((r.get::<_, String>(0)?, r.get::<_, usize>(1)?)))?;
        let mut counts = std::collections::HashMap::new();
        for row in rows {
            let (state, n) = row?;
            counts.insert(JobState::parse(&state).ok_or_else(|| StoreError::Corrupt(format!("state {state:?}")))?, n);
        }
        Ok(counts)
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
        let db = self.db();
        // One job by its id through the id's index; `?1 IS NULL OR id = ?1` would scan them all.
        let filter = match id {
            Some(_) => "id = ?1 AND (?2 IS NULL OR owner = ?2) AND (?3 IS NULL OR state = ?3)",
            None => "?1 IS NULL AND (?2 IS NULL OR owner = ?2) AND (?3 IS NULL OR state = ?3)",
        };
        let mut q = db.prepare_cached(&format!(
            "SELECT id, owner, name, target, runs_on, state, reason, message, attempts, steps,
                    (SELECT COUNT(*) FROM batches b WHERE b.job = jobs.id), priority, lease, pinned, encoding
             FROM jobs WHERE {filter} ORDER BY seq"
        ))?;
        let rows = q.query_map(params![id, owner, state.map(|s| s.name())], |r| {
            Ok((
                r.get::<_, String>(0)?,
                r.get::<_, String>(1)?,
                r.get::<_, String>(2)?,
                r.get::<_, String>(3)?,
                r.get::<_, Option<String>>(4)?,
                r.get::<_, String>(5)?,
                r.get::<_, Option<String>>(6)?,
                r.get::<_, Option<String>>(7)?,
                r.get::<_, u32>(8)?,
                r.get::<_, u32>(9)?,
                r.get::<_, u64>(10)?,
                r.get::<_, i32>(11)?,
                r.get::<_, Option<String>>(12)?,
                r.get::<_, bool>(13)?,
                r.get::<_, String>(14)?,
            ))
        })?;
        let mut out = Vec::new();
        for row in rows {
            let (
                id,
                owner,
                name,
                target,
                runs_on,
                state,
                reason,
                message,
                attempts,
                steps,
                batches,
                priority,
                lease,
                pinned,
                encoding,
            ) = row?;
            let mut t = db.prepare_cached("SELECT state, at_ms FROM transitions WHERE job = ?1 ORDER BY rowid")?;
            let history = t
                .query_map(params![id], |r| Ok((r.get::<_, String>(0)?, r.get::<_, u64>(1)?)))?
                .map(|r| {
                    let (s, at_ms) = r?;
                    let state = JobState::parse(&s).ok_or_else(|| StoreError::Corrupt(format!("state {s:?}")))?;
                    Ok(Transition { state, at_ms })
                })
                .collect::<Result<Vec<_>, StoreError>>()?;
            out.push(JobStatus {
                live: None,
                id,
                owner,
                name,
                target: parse_target(&target)?,
                runs_on: runs_on.as_deref().map(parse_target).transpose()?,
                state: JobState::parse(&state).ok_or_else(|| StoreError::Corrupt(format!("state {state:?}")))?,
                priority,
                reason: reason
                    .map(|r| Reason::parse(&r).ok_or_else(|| StoreError::Corrupt(format!("reason {r:?}"))))
                    .transpose()?,
                message,
                attempts,
                steps,
                batches,
                queue_position: None,
                eta_ms: None,
                lease,
                pinned,
                publication_encoding: parse_encoding(&encoding)?,
                history,
            });
        }
        Ok(out)
    }
}

fn parse_encoding(text: &str) -> Result<PayloadEncoding, StoreError> {
    PayloadEncoding::parse(text).ok_or_else(|| StoreError::Corrupt(format!("publication encoding {text:?}")))
}

fn parse_target(text: &str) -> Result<Target, StoreError> {
    match text {
        "board" => Ok(Target::Board),
        "sim" => Ok(Target::Sim),
        "any" => Ok(Target::Any),
        _ => Err(StoreError::Corrupt(format!("target {text:?}"))),
    }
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
