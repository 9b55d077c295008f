//! What a caller asks of a session: opening (bounded by its quotas before anything is stored),
//! its status, the list, and closing. Its runs are submissions naming it (`submit.rs`); the
//! worker that holds it runs them (`worker.rs`).

use super::*;
use crate::store::NewSession;
use s2_proto::service::{SessionEnd, SessionRequest, SessionStatus, DEFAULT_SESSION_IDLE_MS, MIN_SESSION_MS};

/// Most sessions a listing gives.
const LISTED: u32 = 200;

impl Service {
    /// Queue a session of `who` as `request` asks; it opens when the scheduler grants it a
    /// runner, like a job.
    pub fn open_session(&self, who: &Identity, request: &SessionRequest) -> Result<SessionStatus, ServiceError> {
        let target = request.target;
        if !self.routing.serves(target) && !self.lab_serves(target)? {
            return Err(ServiceError::WrongTarget(target.name().into_owned()));
        }
        if self.draining.load(Ordering::SeqCst) {
            return Err(ServiceError::Draining);
        }
        let quotas = self.auth.quotas(who, &self.quotas);
        if let Some(max) = quotas
            .max_user_priority
            .filter(|&max| !who.is_admin() && request.priority.unsigned_abs() > max.unsigned_abs())
        {
            return Err(ServiceError::Priority { priority: request.priority, max });
        }
        let most = quotas.max_session_ms.unwrap_or(s2_proto::service::DEFAULT_MAX_SESSION_MS);
        let limit_ms = request.limit_ms.unwrap_or(most);
        if limit_ms > most || limit_ms < MIN_SESSION_MS {
            return Err(ServiceError::BadSession {
                field: "limit_ms",
                message: format!("{limit_ms} ms: a session is held {MIN_SESSION_MS} to {most} ms here"),
            });
        }
        let idle_ms = request.idle_ms.unwrap_or(DEFAULT_SESSION_IDLE_MS.min(limit_ms));
        if !(MIN_SESSION_MS..=limit_ms).contains(&idle_ms) {
            return Err(ServiceError::BadSession {
                field: "idle_ms",
                message: format!(
                    "{idle_ms} ms: the idle timeout is {MIN_SESSION_MS} ms to the time limit ({limit_ms} ms)"
                ),
            });
        }
        quotas.check_session(&self.store, &who.user, target)?;
        let id = format!("s{:x}-{:04x}", now_ms(), self.next_id.fetch_add(1, Ordering::SeqCst) & 0xFFFF);
        self.store.open_session(&NewSession {
            id: &id,
            owner: &who.user,
            target,
            priority: request.priority,
            limit_ms,
            idle_ms,
        })?;
        tracing::info!(%id, owner = %who.user, %target, limit_ms, idle_ms, "session asked for");
        self.wake_workers();
        self.store.session_of(&id)?.ok_or(ServiceError::NoSession(id))
    }

    /// Session `id`, if `who` may see it (its owner, or an admin).
    pub fn session_status(&self, who: &Identity, id: &str) -> Result<SessionStatus, ServiceError> {
        match self.store.session_of(id)? {
            Some(status) if who.may_see(&status.owner) => Ok(status),
            _ => Err(ServiceError::NoSession(id.to_string())),
        }
    }

    /// The sessions `who` may see, newest first; closed ones too if `closed`.
    pub fn list_sessions(&self, who: &Identity, closed: bool) -> Result<Vec<SessionStatus>, ServiceError> {
        let owner = (!who.is_admin()).then_some(who.user.as_str());
        Ok(self.store.sessions(owner, closed, LISTED)?)
    }

    /// Close session `id`: its owner closes it, an admin ends it. A queued session closes at
    /// once; an open one once the run under way (if any) has ended.
    pub fn close_session(&self, who: &Identity, id: &str) -> Result<SessionStatus, ServiceError> {
        let status = self.session_status(who, id)?;
        let end = if who.user == status.owner { SessionEnd::Closed } else { SessionEnd::Ended };
        self.store.ask_to_close_session(id, end)?;
        tracing::info!(%id, by = %who.user, end = end.name(), "session closing");
        self.wake_workers();
        self.session_status(who, id)
    }
}
