//! Sessions in the store: asked for (queued with the jobs, after those queued before), granted
//! to a worker, asked to close (by their owner or an admin, from any service of the lab), and
//! closed, their runs that had not started cancelled. A session's runs are jobs of its id; no
//! other worker takes them.

use super::lab::{orphaned_claims, INTERRUPTED, OWN_CLAIMS};
use super::sql::{args, Row};
use super::{notify_queued, now_ms, parse_target, target_list, Claimed, Queued, Store, StoreError};
use s2_proto::service::{JobState, SessionEnd, SessionState, SessionStatus, Target};

/// A session as its opening stores it.
#[derive(Debug, Clone, Copy)]
pub struct NewSession<'a> {
    /// Its id.
    pub id: &'a str,
    /// Who holds it.
    pub owner: &'a str,
    /// Where its runs go.
    pub target: Target,
    /// Its place among the owner's jobs.
    pub priority: i32,
    /// How long it may be held once granted.
    pub limit_ms: u64,
    /// How long it may go without a run.
    pub idle_ms: u64,
}

/// A session as the worker that holds it needs it.
#[derive(Debug, Clone, PartialEq)]
pub struct HeldSession {
    /// Its id.
    pub id: String,
    /// Who holds it.
    pub owner: String,
    /// When it was granted.
    pub opened_ms: u64,
    /// How long it may be held.
    pub limit_ms: u64,
    /// How long it may go without a run.
    pub idle_ms: u64,
}

/// The columns of a [`SessionStatus`], in [`session_status`]'s order. A run's time is from its
/// start (its first `mapping` or `running`) to its end, read from its transitions: nothing is
/// written for a session at each run.
const STATUS: &str = "id, owner, target, runs_on, state, ended, limit_ms, idle_ms, created_ms, opened_ms, closed_ms,
     (SELECT CAST(COALESCE(SUM(j.ended_ms - (SELECT MIN(t.at_ms) FROM transitions t
                                            WHERE t.job = j.id AND t.state IN ('mapping', 'running'))), 0) AS BIGINT)
        FROM jobs j WHERE j.session = sessions.id AND j.ended_ms IS NOT NULL),
     (SELECT COUNT(*) FROM jobs WHERE jobs.session = sessions.id)";

fn session_status(row: &Row, now: u64) -> Result<SessionStatus, StoreError> {
    let state: String = row.get(4)?;
    let state = SessionState::parse(&state).ok_or_else(|| StoreError::Corrupt(format!("session state {state:?}")))?;
    let ended = row
        .get::<Option<String>>(5)?
        .map(|e| SessionEnd::parse(&e).ok_or_else(|| StoreError::Corrupt(format!("session end {e:?}"))))
        .transpose()?;
    let (opened_ms, closed_ms): (Option<u64>, Option<u64>) = (row.get(9)?, row.get(10)?);
    Ok(SessionStatus {
        id: row.get(0)?,
        owner: row.get(1)?,
        target: parse_target(&row.get::<String>(2)?)?,
        runs_on: row.get::<Option<String>>(3)?.as_deref().map(parse_target).transpose()?,
        state,
        ended,
        limit_ms: row.get(6)?,
        idle_ms: row.get(7)?,
        created_ms: row.get(8)?,
        opened_ms,
        closed_ms,
        held_ms: opened_ms.map_or(0, |opened| closed_ms.unwrap_or(now).saturating_sub(opened)),
        run_ms: row.get(11)?,
        runs: row.get(12)?,
    })
}

impl Store {
    /// Queue a session: it takes its place after every job queued before it.
    pub fn open_session(&self, new: &NewSession<'_>) -> Result<(), StoreError> {
        let NewSession { id, owner, target, priority, limit_ms, idle_ms } = *new;
        self.transaction(|tx| {
            tx.execute(
                "INSERT INTO sessions (id, owner, target, state, after_seq, priority, limit_ms, idle_ms, created_ms)
                 VALUES (?1, ?2, ?3, 'queued', (SELECT COALESCE(MAX(seq), 0) FROM jobs), ?4, ?5, ?6, ?7)",
                args![id, owner, &*target.name(), priority, limit_ms, idle_ms, now_ms()],
            )?;
            notify_queued(tx)
        })
    }

    /// The queued sessions a worker serving `serves` may take, as queue entries.
    pub fn queued_sessions(&self, serves: &[Target]) -> Result<Vec<Queued>, StoreError> {
        let sql = format!(
            "SELECT after_seq, id, owner, priority FROM sessions WHERE state = 'queued' AND target IN ({}) ORDER BY after_seq",
            target_list(serves)
        );
        let rows = self.session(|s| s.query(&sql, &[]))?;
        rows.iter()
            .map(|r| {
                Ok(Queued {
                    seq: r.get(0)?,
                    id: r.get(1)?,
                    owner: r.get(2)?,
                    priority: r.get(3)?,
                    live: false,
                    crashes: 0,
                    session: true,
                })
            })
            .collect()
    }

    /// Grant queued session `id` to this service's runner for `runs_on`; `None` if it is no
    /// longer queued (closed meanwhile, or granted by another service of the lab).
    pub fn grant_session(&self, id: &str, runs_on: Target) -> Result<Option<HeldSession>, StoreError> {
        let me = self.member_name();
        let now = now_ms();
        let row = self.transaction(|tx| {
            let lock = if tx.postgres() { " FOR UPDATE SKIP LOCKED" } else { "" };
            let row = tx.query_opt(
                &format!("SELECT owner, limit_ms, idle_ms FROM sessions WHERE id = ?1 AND state = 'queued'{lock}"),
                args![id],
            )?;
            if row.is_some() {
                tx.execute(
                    "UPDATE sessions SET state = 'open', runs_on = ?2, opened_ms = ?3, claimed_by = ?4
                     WHERE id = ?1",
                    args![id, &*runs_on.name(), now, me.as_ref()],
                )?;
            }
            Ok(row)
        })?;
        row.map(|row| {
            Ok(HeldSession {
                id: id.to_string(),
                owner: row.get(0)?,
                opened_ms: now,
                limit_ms: row.get(1)?,
                idle_ms: row.get(2)?,
            })
        })
        .transpose()
    }

    /// Session `id`, or `None` for an unknown id.
    pub fn session_of(&self, id: &str) -> Result<Option<SessionStatus>, StoreError> {
        let row = self.session(|s| s.query_opt(&format!("SELECT {STATUS} FROM sessions WHERE id = ?1"), args![id]))?;
        row.map(|row| session_status(&row, now_ms())).transpose()
    }

    /// Sessions, newest first: `owner`'s (all with `None`), and only those not closed unless
    /// `closed` (at most `limit`).
    pub fn sessions(&self, owner: Option<&str>, closed: bool, limit: u32) -> Result<Vec<SessionStatus>, StoreError> {
        let rows = self.session(|s| {
            s.query(
                &format!(
                    "SELECT {STATUS} FROM sessions WHERE (CAST(?1 AS TEXT) IS NULL OR owner = ?1)
                       AND (?2 = 1 OR state <> 'closed') ORDER BY created_ms DESC, id DESC LIMIT ?3"
                ),
                args![owner, closed, limit],
            )
        })?;
        let now = now_ms();
        rows.iter().map(|row| session_status(row, now)).collect()
    }

    /// How many sessions are in each state.
    pub fn session_counts(&self) -> Result<std::collections::HashMap<SessionState, usize>, StoreError> {
        let rows = self.session(|s| s.query("SELECT state, COUNT(*) FROM sessions GROUP BY state", &[]))?;
        rows.iter()
            .map(|r| {
                let state: String = r.get(0)?;
                let state = SessionState::parse(&state)
                    .ok_or_else(|| StoreError::Corrupt(format!("session state {state:?}")))?;
                Ok((state, r.get(1)?))
            })
            .collect()
    }

    /// Per owner, the milliseconds since `since_ms` their board sessions held the board, and the
    /// milliseconds of those sessions' runs (all of a session's runs that reaches past it).
    pub fn session_usage_since(
        &self,
        since_ms: u64,
    ) -> Result<std::collections::HashMap<String, (u64, u64)>, StoreError> {
        let rows = self.session(|s| {
            s.query(
                &format!(
                    "SELECT {STATUS} FROM sessions
                     WHERE runs_on = 'board' AND opened_ms IS NOT NULL AND (closed_ms IS NULL OR closed_ms >= ?1)"
                ),
                args![since_ms],
            )
        })?;
        let now = now_ms();
        let mut usage = std::collections::HashMap::new();
        for row in rows {
            let session = session_status(&row, now)?;
            let opened = session.opened_ms.unwrap_or(now);
            let entry: &mut (u64, u64) = usage.entry(session.owner).or_default();
            entry.0 += session.closed_ms.unwrap_or(now).saturating_sub(opened.max(since_ms));
            entry.1 += session.run_ms;
        }
        Ok(usage)
    }

    /// Sessions of `owner` queued or open.
    pub fn sessions_held(&self, owner: &str) -> Result<u32, StoreError> {
        let row = self.session(|s| {
            s.query_one("SELECT COUNT(*) FROM sessions WHERE owner = ?1 AND state <> 'closed'", args![owner])
        })?;
        row.get(0)
    }

    /// Ask session `id` to close for `end`: a queued one closes at once; an open one is closed
    /// by the worker holding it, after the run under way. Its state, `None` if unknown.
    pub fn ask_to_close_session(&self, id: &str, end: SessionEnd) -> Result<Option<SessionState>, StoreError> {
        let state = self.session(|s| s.query_opt("SELECT state FROM sessions WHERE id = ?1", args![id]))?;
        let Some(state) = state.map(|row| row.get::<String>(0)).transpose()? else { return Ok(None) };
        match SessionState::parse(&state) {
            Some(SessionState::Queued) => {
                self.close_session(id, end)?;
            }
            Some(SessionState::Open) => {
                self.session(|s| {
                    s.execute(
                        "UPDATE sessions SET close_asked = ?2 WHERE id = ?1 AND close_asked IS NULL",
                        args![id, end.name()],
                    )
                })?;
            }
            _ => {}
        }
        self.session_of(id).map(|status| status.map(|s| s.state))
    }

    /// What session `id`'s holder must do now: the reason it closes, if any (asked for, or its
    /// time limit reached; or its idle timeout, counted from its grant or its last run's end,
    /// when no run waits).
    pub fn session_due(&self, held: &HeldSession) -> Result<Option<SessionEnd>, StoreError> {
        let row = self.session(|s| {
            s.query_one(
                "SELECT close_asked, (SELECT MAX(ended_ms) FROM jobs WHERE session = ?1),
                        (SELECT COUNT(*) FROM jobs WHERE session = ?1 AND state = 'queued')
                 FROM sessions WHERE id = ?1",
                args![&held.id],
            )
        })?;
        let (asked, last_run, waiting): (Option<String>, Option<u64>, u64) = (row.get(0)?, row.get(1)?, row.get(2)?);
        let active = last_run.unwrap_or(0).max(held.opened_ms);
        let now = now_ms();
        Ok(match asked.as_deref().and_then(SessionEnd::parse) {
            Some(end) => Some(end),
            None if now >= held.opened_ms.saturating_add(held.limit_ms) => Some(SessionEnd::Limit),
            None if waiting == 0 && now >= active.saturating_add(held.idle_ms) => Some(SessionEnd::Idle),
            None => None,
        })
    }

    /// Claim the next queued run of session `id` (see [`Store::claim_id`]).
    pub fn next_session_run(&self, id: &str, first_state: JobState) -> Result<Option<Claimed>, StoreError> {
        let row = self.session(|s| {
            s.query_opt("SELECT id FROM jobs WHERE session = ?1 AND state = 'queued' ORDER BY seq LIMIT 1", args![id])
        })?;
        match row {
            Some(row) => self.claim_id(&row.get::<String>(0)?, first_state),
            None => Ok(None),
        }
    }

    /// Close session `id` for `end`; its runs not yet started are cancelled (its finished runs
    /// stay). A closed session stays closed.
    pub fn close_session(&self, id: &str, end: SessionEnd) -> Result<(), StoreError> {
        self.transaction(|tx| close_in(tx, id, end, now_ms()))
    }

    /// Close the sessions this service held when it last stopped, and those of services gone
    /// silent: their runner's state went with the service. Their ids.
    pub fn close_interrupted_sessions(&self, orphans_only: bool) -> Result<Vec<String>, StoreError> {
        let me = self.member_name();
        let whose = if orphans_only { orphaned_claims() } else { OWN_CLAIMS.to_string() };
        if orphans_only && me.is_none() {
            return Ok(Vec::new());
        }
        self.transaction(|tx| {
            let lock = if tx.postgres() { " FOR UPDATE SKIP LOCKED" } else { "" };
            let rows = tx.query(
                &format!("SELECT id FROM sessions WHERE state = 'open' AND {whose}{lock}"),
                args![me.as_ref()],
            )?;
            let ids: Vec<String> = rows.iter().map(|r| r.get(0)).collect::<Result<_, _>>()?;
            let at = now_ms();
            for id in &ids {
                close_in(tx, id, SessionEnd::Interrupted, at)?;
            }
            Ok(ids)
        })
    }
}

/// Close session `id` in `tx` at `at`: a run it had under way fails as interrupted (a crash
/// took it), its queued runs are cancelled.
fn close_in(tx: &mut super::sql::Session<'_, '_>, id: &str, end: SessionEnd, at: u64) -> Result<(), StoreError> {
    let closed = tx.execute(
        "UPDATE sessions SET state = 'closed', ended = ?2, closed_ms = ?3 WHERE id = ?1 AND state <> 'closed'",
        args![id, end.name(), at],
    )?;
    if closed == 0 {
        return Ok(());
    }
    let message = format!("its session closed ({}) before it ran", end.name());
    let ends = [
        ("state = 'queued'", "cancelled", "session_closed", message.as_str()),
        (INTERRUPTED, "failed", "interrupted", "the service holding its session stopped during the run"),
    ];
    for (which, state, reason, message) in ends {
        let runs = tx.query(&format!("SELECT id FROM jobs WHERE session = ?1 AND {which}"), args![id])?;
        for run in runs {
            let run: String = run.get(0)?;
            tx.execute(
                "UPDATE jobs SET state = ?2, reason = ?3, message = ?4, ended_ms = ?5 WHERE id = ?1",
                args![&run, state, reason, message, at],
            )?;
            tx.execute("INSERT INTO transitions (job, state, at_ms) VALUES (?1, ?2, ?3)", args![&run, state, at])?;
        }
    }
    Ok(())
}
