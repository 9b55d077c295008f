//! What a caller asks of a job before it runs: submission (validated, quota-checked and
//! durable before it is answered), mapping without running, and cancellation.

use super::*;
use s2_proto::service::{Warning, WarningCode};
use s2_proto::ValidJob;

impl Service {
    /// The job `owner` submitted before with idempotency `key`, if its submission hashed to
    /// `hash`; a conflict if it was another; `None` if the key is new.
    fn resubmitted(&self, owner: &str, key: &str, hash: &str) -> Result<Option<JobStatus>, ServiceError> {
        match self.store.idempotent(owner, key)? {
            Some((id, first)) if first == hash => Ok(self.status_of(&id)?),
            Some((id, _)) => Err(ServiceError::IdempotencyConflict { key: key.into(), id }),
            None => Ok(None),
        }
    }

    /// Validate and store a job of `who` (an admin may submit for another owner); it is durable
    /// when this returns. A submission with an idempotency key the owner used before is answered
    /// with that job.
    pub fn submit(&self, who: &Identity, submission: &Submission) -> Result<JobStatus, ServiceError> {
        let Submission { priority, job, .. } = submission;
        let owner = if who.is_admin() && !submission.owner.is_empty() { &submission.owner } else { &who.user };
        // A session's run goes where the session is held.
        let target = match &submission.session {
            Some(id) => self.session_target(owner, id, submission)?,
            None => self.routing.target_of(submission)?,
        };
        s2_proto::zenoh_api::check_user_name(owner)
            .map_err(|error| ServiceError::BadOwner { owner: owner.clone(), error })?;
        // What makes a retry the same submission: what runs, where and how, for this owner (the
        // encoding of its publications follows the API it came through).
        let hash = submission_hash(&Submission {
            owner: owner.clone(),
            idempotency_key: None,
            publication_encoding: None,
            ..submission.clone()
        });
        let key = submission.idempotency_key.as_deref();
        if let Some(key) = key {
            Submission::check_idempotency_key(key).map_err(ServiceError::BadIdempotencyKey)?;
            // A retry is answered before anything that the first submission changed (quotas).
            if let Some(status) = self.resubmitted(owner, key, &hash)? {
                return Ok(status);
            }
        }
        if submission.live.is_some() && owner != &who.user {
            return Err(ServiceError::InvalidLive(format!(
                "owner {owner:?}: a live job's lease is held by its owner's messages alone; submit it with {owner}'s token"
            )));
        }
        // A batch job may wait for another service of the lab; a live job runs here.
        if !self.routing.serves(target) && (submission.live.is_some() || !self.lab_serves(target)?) {
            return Err(ServiceError::WrongTarget(target.name().into_owned()));
        }
        if self.draining.load(Ordering::SeqCst) {
            return Err(ServiceError::Draining);
        }
        let valid = validate(job, &self.limits).map_err(ServiceError::Invalid)?;
        if let Some(live) = &submission.live {
            check_live(job, live)?;
        }
        let owner_identity = Identity { user: owner.clone(), ..who.clone() };
        let quotas = self.auth.quotas(&owner_identity, &self.quotas);
        if let Some(max) =
            quotas.max_user_priority.filter(|&max| !who.is_admin() && priority.unsigned_abs() > max.unsigned_abs())
        {
            return Err(ServiceError::Priority { priority: *priority, max });
        }
        quotas.check(&self.store, owner, target, job)?;
        let limits = quotas.job_limits();
        // Services of a lab count from random places; two that met on an id take the next one.
        let id = loop {
            let id = format!("{:x}-{:04x}", now_ms(), self.next_id.fetch_add(1, Ordering::SeqCst) & 0xFFFF);
            match self.store.submit_new(&crate::store::NewJob {
                id: &id,
                owner,
                target,
                priority: *priority,
                job,
                live: submission.live.as_ref(),
                idempotency_key: key.map(|key| (key, hash.as_str())),
                limits: &limits,
                publication_encoding: submission.publication_encoding.unwrap_or_default(),
                session: submission.session.as_deref(),
            }) {
                Err(StoreError::DuplicateId(_)) => continue,
                Err(StoreError::SessionClosed(session)) => return Err(ServiceError::SessionClosed(session)),
                // The same submission at the same moment: the other one's job is this one's.
                Err(StoreError::DuplicateKey(key)) => {
                    return self.resubmitted(owner, &key, &hash)?.ok_or(ServiceError::NotFound(key));
                }
                outcome => break outcome.map(|()| id)?,
            }
        };
        if let Some(live) = &submission.live {
            self.live_link(&id, owner, live);
        }
        self.wake_workers();
        self.job_changed(&id);
        let warnings = self.tick_warnings(&target, &valid, submission.live.as_ref());
        let status = self.status_of(&id)?.ok_or(ServiceError::NotFound(id))?;
        Ok(JobStatus { warnings, ..status })
    }

    /// Warnings for a job bound for this service's board: where its mapping's slowest PE's own
    /// work (`budget::tick`, before the spikes it receives) takes more than `budget::WARN_SHARE`
    /// of the tick the board runs at (the live tick, the board's pace, or the chip's default).
    fn tick_warnings(&self, target: &Target, job: &ValidJob, live: Option<&Live>) -> Vec<Warning> {
        use s2_board::budget::{OwnWork, DEFAULT_TICK};
        if !matches!(target, Target::Board | Target::OnBoard(_)) {
            return Vec::new();
        }
        let Some((board, options)) = self.routing.board() else { return Vec::new() };
        // A job that does not map is told so when it runs, as without this warning.
        let Ok(mapping) = s2_board::mapper::map(job, &options) else { return Vec::new() };
        let Some(slowest) = OwnWork::slowest(&mapping.images) else { return Vec::new() };
        let tick = live
            .and_then(|l| l.tick_us)
            .map(|us| std::time::Duration::from_micros(u64::from(us)))
            .or(board.pace())
            .unwrap_or(DEFAULT_TICK);
        let tick_us = tick.as_secs_f64() * 1e6;
        if !slowest.warns(tick_us) {
            return Vec::new();
        }
        vec![Warning {
            code: WarningCode::TickOverrun,
            message: format!(
                "{} is predicted to take {:.1} µs of each {tick_us:.0} µs tick before the spikes it receives: ticks may overrun",
                mapping.describe_pe(job, slowest.image),
                slowest.us
            ),
        }]
    }

    /// Where a run of `owner`'s session `id` goes: the runner the session holds (or will).
    fn session_target(&self, owner: &str, id: &str, submission: &Submission) -> Result<Target, ServiceError> {
        let session = match self.store.session_of(id)? {
            Some(session) if session.owner == owner => session,
            _ => return Err(ServiceError::NoSession(id.to_string())),
        };
        if submission.live.is_some() {
            return Err(ServiceError::InvalidLive(
                "a live job holds its runner itself: submit it without a session".to_string(),
            ));
        }
        if session.state == s2_proto::service::SessionState::Closed {
            return Err(ServiceError::SessionClosed(id.to_string()));
        }
        Ok(session.runs_on.unwrap_or(session.target))
    }

    /// Map `request`'s job onto its board (by default this service's) without running it: where
    /// its populations would sit and what memory they would take, or which does not fit. The
    /// job passes the limits of a submission first, which bound the mapper's work.
    pub fn map(&self, request: &MapRequest) -> Result<MappingReport, ServiceError> {
        let own = self.routing.board().map(|(_, options)| options);
        let options = match (&request.board, own) {
            (Some(name), own) => {
                let board = BoardKind::parse(name).map_err(|e| ServiceError::BadBoard(e.to_string()))?;
                MapOptions { board, ..own.filter(|o| o.board == board).unwrap_or_default() }
            }
            (None, Some(own)) => own,
            (None, None) => {
                let message = format!("this service has no board: name one, {}", BoardKind::listed());
                return Err(ServiceError::BadBoard(message));
            }
        };
        let job = validate(&request.job, &self.limits).map_err(ServiceError::Invalid)?;
        let mapping = s2_board::mapper::map(&job, &options).map_err(|error| {
            let index = error.population().and_then(|name| job.population_index(name));
            ServiceError::DoesNotFit { field: index.map(|i| format!("job.network.populations[{i}]")), error }
        })?;
        Ok(mapping.report(&job))
    }

    /// Cancel a queued or running job of `who`.
    pub fn cancel(&self, who: &Identity, id: &str) -> Result<JobStatus, ServiceError> {
        let state = self.status(who, id)?.state;
        if state.is_terminal() {
            return Err(ServiceError::Ended { id: id.into(), state });
        }
        if state == JobState::Queued {
            self.store.transition(id, JobState::Cancelled, Some(Reason::Cancelled), Some("cancelled before it ran"))?;
        } else if let Some(flag) = self.cancels.lock().unwrap().get(id) {
            flag.store(true, Ordering::SeqCst);
        } else {
            // Another service of the lab runs it: it hears within its next heartbeat.
            self.store.ask_cancel(id)?;
        }
        self.job_changed(id);
        self.status(who, id)
    }
}

/// Largest sequence generator a live job may steer by its design (`live.seqgen`).
pub(crate) const MAX_LIVE_SEQGEN_NODES: u32 = 1024;

/// A submission's SHA-256, in hex: what an idempotency key is checked against.
pub(super) fn submission_hash(submission: &Submission) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(s2_proto::codec::to_postcard(submission)).iter().map(|b| format!("{b:02x}")).collect()
}

/// Refuse live settings the job cannot honour, naming the field.
pub(super) fn check_live(job: &Job, live: &Live) -> Result<(), ServiceError> {
    if live.tick_us == Some(0) {
        return Err(ServiceError::InvalidLive("live.tick_us: must be at least 1 µs (leave it out to run free)".into()));
    }
    if let Some(spec) = &live.seqgen {
        use s2_engine::seqgen::names;
        // The live control measures the design's tuning curves as the job starts: a batch of
        // one copy per ISI of the grid, whose cost grows with the nodes.
        if spec.nodes > MAX_LIVE_SEQGEN_NODES {
            return Err(ServiceError::InvalidLive(format!(
                "live.seqgen.nodes: {} nodes; live control measures its tuning curves at the start, for at most {MAX_LIVE_SEQGEN_NODES} nodes",
                spec.nodes
            )));
        }
        for name in [names::WTA, names::READOUT, names::ASCENDING_DRIVE, names::DESCENDING_DRIVE, names::READOUT_DRIVE]
        {
            match job.network.populations.iter().find(|p| p.name == name) {
                Some(p) if p.size == spec.nodes => {}
                Some(p) => {
                    return Err(ServiceError::InvalidLive(format!(
                        "live.seqgen.nodes: {} nodes, but population {name:?} has {} neurons",
                        spec.nodes, p.size
                    )))
                }
                None => {
                    return Err(ServiceError::InvalidLive(format!(
                        "live.seqgen: the job has no population {name:?}: is it a designed sequence generator?"
                    )))
                }
            }
        }
    }
    Ok(())
}
