//! The job service: the requests of both APIs. Every request names who asks ([`Identity`]):
//! users reach only their own jobs, admins all jobs and the admin actions. Submissions are
//! validated and stored before they are answered; the workers (`worker.rs`) run them.

use crate::auth::{Auth, Identity};
use crate::error::ServiceError;
use crate::events::{Events, JobEvent, JobRef};
use crate::live::LiveLink;
use crate::metrics::{Metrics, ServiceView};
use crate::quota::Quotas;
use crate::routing::{Routing, RunnerTargets};
use crate::scheduler::{Fifo, Scheduler};
use crate::store::{now_ms, Store, StoreError};
use s2_board::board::BoardKind;
use s2_board::mapper::MapOptions;
use s2_proto::live::{Live, LiveMessage};
use s2_proto::mapping::{MapRequest, MappingReport};
use s2_proto::service::{
    AdminAction, AdminState, ChipLimits, JobState, JobStatus, LabView, OwnerUsage, QueueEntry, Reason,
    ServiceDescription, Submission, Target, LAB_QUEUE_ENTRIES,
};
use s2_proto::{validate, Job, Limits, SpikeBatch};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

/// How a service is set up beyond its runners.
pub struct Settings {
    /// The order in which workers take queued jobs.
    pub scheduler: Box<dyn Scheduler>,
    /// The service's quotas, under the tokens file's group and user quotas.
    pub quotas: Quotas,
    /// Who may call.
    pub auth: Auth,
    /// Board faults in a row that quarantine the board.
    pub quarantine_after: u32,
    /// Longest wall time of a live job.
    pub max_live: Option<Duration>,
    /// How long ended jobs are kept (unless pinned); `None` keeps them until their owner's
    /// store use passes its quota.
    pub retention: Option<Duration>,
    /// The service's name in the lab (unique among the services sharing its store); `None`:
    /// the service's own name.
    pub lab_name: Option<String>,
}

impl Default for Settings {
    /// FIFO, no quotas, one random admin token (see [`Auth::local_token`]), quarantine after 3.
    fn default() -> Self {
        Settings {
            scheduler: Box::new(Fifo),
            quotas: Quotas::default(),
            auth: Auth::single(s2_client::token::new_token(), Identity::admin("local")),
            quarantine_after: 3,
            max_live: None,
            retention: Some(crate::config::DEFAULT_RETENTION),
            lab_name: None,
        }
    }
}

/// A job service: its store, runners, scheduler and the state its workers share.
pub struct Service {
    /// The service's name (`s2-gateway`, `s2-sim`), in logs and metrics.
    pub name: String,
    /// The durable job store.
    pub store: Store,
    /// Who may call.
    pub auth: Auth,
    /// Every job's outputs, to followers and the zenoh publisher.
    pub events: Arc<Events>,
    /// What the service counts as it runs.
    pub metrics: Metrics,
    pub(crate) routing: Routing,
    pub(crate) scheduler: Box<dyn Scheduler>,
    quotas: Quotas,
    limits: Limits,
    pub(crate) max_live: Option<Duration>,
    pub(crate) retention: Option<Duration>,
    /// The service's name in the lab.
    pub(crate) lab_name: String,
    /// Cancellation flags of the running jobs.
    pub(crate) cancels: Mutex<HashMap<String, Arc<AtomicBool>>>,
    /// Wakes idle workers on a new job or an admin action.
    pub(crate) work: (Mutex<u64>, Condvar),
    next_id: AtomicU64,
    pub(crate) shutdown: AtomicBool,
    pub(crate) paused: AtomicBool,
    /// Read by a worker from its pause check to its last claim, written by a pause.
    pub(crate) claim_gate: std::sync::RwLock<()>,
    draining: AtomicBool,
    /// Live jobs since the service started (their counters outlive the run).
    lives: Mutex<HashMap<String, Arc<LiveLink>>>,
    /// The lab as an admin sees it, and when it was taken: every caller's view within
    /// [`LAB_VIEW_AGE`] is made from it, so followers of the lab cost the store nothing more.
    lab_view: Mutex<Option<(std::time::Instant, LabView)>>,
}

/// How old the lab's view may be when a caller asks for it.
const LAB_VIEW_AGE: Duration = Duration::from_secs(1);

impl Service {
    /// A service with default [`Settings`]; `runners` pairs each runner with the submission
    /// targets it takes.
    pub fn new(name: &str, store: Store, runners: Vec<RunnerTargets>) -> Arc<Service> {
        Service::with(name, store, runners, Settings::default())
    }

    /// A service with `settings`.
    pub fn with(name: &str, store: Store, mut runners: Vec<RunnerTargets>, settings: Settings) -> Arc<Service> {
        let lab_name = settings.lab_name.unwrap_or_else(|| name.to_string());
        // A board's runner also takes the jobs that name its board (a name the lab refuses
        // stops the service at its start, in `Store::join`).
        if let Ok(own) = s2_proto::service::MemberName::new(&lab_name) {
            for (runner, targets) in &mut runners {
                if runner.target() == Target::Board {
                    targets.push(Target::OnBoard(own));
                }
            }
        }
        let routing = Routing::new(runners, settings.quarantine_after);
        Arc::new(Service {
            metrics: Metrics::new(name, routing.serves(Target::Board)),
            name: name.into(),
            store,
            auth: settings.auth,
            events: Arc::new(Events::default()),
            routing,
            scheduler: settings.scheduler,
            // No job writes without bound, whatever the configuration leaves out.
            quotas: settings.quotas.over(&Quotas::DEFAULT_OUTPUT),
            limits: Limits::default(),
            max_live: settings.max_live,
            retention: settings.retention,
            lab_name,
            cancels: Mutex::new(HashMap::new()),
            work: (Mutex::new(0), Condvar::new()),
            next_id: AtomicU64::new(random_u16() as u64),
            shutdown: AtomicBool::new(false),
            paused: AtomicBool::new(false),
            claim_gate: std::sync::RwLock::new(()),
            draining: AtomicBool::new(false),
            lives: Mutex::new(HashMap::new()),
            lab_view: Mutex::new(None),
        })
    }

    /// A job's status as `who` may see it: with, while queued, its place in its runner's queue
    /// and an ETA. Another user's job is not found.
    pub fn status(&self, who: &Identity, id: &str) -> Result<JobStatus, ServiceError> {
        match self.status_of(id)? {
            Some(status) if who.may_see(&status.owner) => Ok(status),
            _ => Err(ServiceError::NotFound(id.into())),
        }
    }

    pub(crate) fn status_of(&self, id: &str) -> Result<Option<JobStatus>, StoreError> {
        let Some(mut status) = self.store.status(id)? else { return Ok(None) };
        self.annotate(std::slice::from_mut(&mut status))?;
        Ok(Some(status))
    }

    /// What the store does not know: queued jobs' places and ETAs, live jobs' counters.
    fn annotate(&self, jobs: &mut [JobStatus]) -> Result<(), StoreError> {
        self.place(jobs)?;
        let lives = self.lives.lock().unwrap();
        for job in jobs {
            job.live = lives.get(&job.id).map(|link| link.counters());
        }
        Ok(())
    }

    fn place(&self, jobs: &mut [JobStatus]) -> Result<(), StoreError> {
        if !jobs.iter().any(|j| j.state == JobState::Queued) {
            return Ok(());
        }
        for index in 0..self.routing.len() {
            let takes = self.routing.takes(index);
            let order = self.scheduler.order(&self.store, &takes)?;
            let (mean, running_for) = self.store.run_times(self.routing.runner(index).target())?;
            for job in jobs.iter_mut().filter(|j| j.state == JobState::Queued && takes.contains(&j.target)) {
                if let Some(k) = order.iter().position(|q| q.id == job.id) {
                    job.queue_position = Some(k as u32 + 1);
                    job.eta_ms = eta(mean, running_for, k);
                }
            }
        }
        Ok(())
    }

    /// Live job `id`'s link: made at submission (or when the service starts, for a job queued
    /// before a restart), so that inputs sent while the job waits in the queue are kept for its
    /// start.
    pub(crate) fn live_link(&self, id: &str, owner: &str, live: &Live) -> Arc<LiveLink> {
        let mut lives = self.lives.lock().unwrap();
        lives.entry(id.to_string()).or_insert_with(|| Arc::new(LiveLink::new(owner, live))).clone()
    }

    /// A message from `who` to their live job, queued or running.
    pub fn live_input(&self, who: &Identity, id: &str, message: LiveMessage) -> Result<(), ServiceError> {
        let link = self.lives.lock().unwrap().get(id).cloned();
        let running = || self.store.state(id).ok().flatten().is_some_and(|s| !s.is_terminal());
        match link {
            Some(link) if who.may_see(&link.owner) && running() => {
                link.push(message, who.user == link.owner);
                Ok(())
            }
            Some(link) if !who.may_see(&link.owner) => Err(ServiceError::NotFound(id.into())),
            _ => {
                self.status(who, id)?;
                Err(ServiceError::NotLive(id.into()))
            }
        }
    }

    /// Jobs (as [`Store::list`]) with places and counters filled in: a user's own, or for an admin
    /// everyone's (or `owner`'s).
    pub fn list(
        &self,
        who: &Identity,
        owner: Option<&str>,
        state: Option<JobState>,
    ) -> Result<Vec<JobStatus>, ServiceError> {
        let owner = if who.is_admin() { owner } else { Some(who.user.as_str()) };
        let mut list = self.store.list(None, owner, state)?;
        self.annotate(&mut list)?;
        Ok(list)
    }

    /// Stored batches of a job `who` may see, from `from_seq`.
    pub fn batches(
        &self,
        who: &Identity,
        id: &str,
        from_seq: u64,
        mut each: impl FnMut(&SpikeBatch),
    ) -> Result<(), ServiceError> {
        self.status(who, id)?;
        // A page at a time: a reader holds a page, never the run.
        let mut next = from_seq;
        loop {
            let page = self.store.batches_page(id, next, 64, 1 << 20)?;
            let Some(last) = page.last() else { return Ok(()) };
            next = last.seq + 1;
            page.iter().for_each(&mut each);
        }
    }

    /// Pin (or unpin) a job of `who`: a pinned job outlives the retention.
    pub fn pin(&self, who: &Identity, id: &str, pinned: bool) -> Result<JobStatus, ServiceError> {
        self.status(who, id)?;
        self.store.pin(id, pinned)?;
        self.status(who, id)
    }

    /// Delete what the retention no longer keeps: ended, unpinned jobs older than the retention,
    /// and each owner's oldest beyond their store quota. A few at a time, each in its own small
    /// transactions, so that running jobs never wait long on the store. Returns how many went.
    pub fn compact(&self) -> Result<usize, StoreError> {
        const AT_ONCE: usize = 64;
        let cutoff = self.retention.map_or(0, |keep| now_ms().saturating_sub(keep.as_millis() as u64));
        let max_bytes = |owner: &str| {
            let who = self.auth.identity_of(owner).unwrap_or_else(|| Identity::user(owner));
            self.auth.quotas(&who, &self.quotas).max_store_bytes_per_user.unwrap_or(u64::MAX)
        };
        let mut deleted = 0;
        loop {
            let doomed = self.store.expired(cutoff, max_bytes, AT_ONCE)?;
            for id in &doomed {
                self.store.delete(id)?;
            }
            deleted += doomed.len();
            if doomed.len() < AT_ONCE {
                return Ok(deleted);
            }
        }
    }

    /// A completed job's result.
    pub fn result(&self, who: &Identity, id: &str) -> Result<s2_proto::RunResult, ServiceError> {
        let status = self.status(who, id)?;
        self.store.result(id)?.ok_or_else(|| ServiceError::NotCompleted { id: id.into(), state: status.state })
    }

    /// The stored bytes of the record of a completed job's result `who` may see (its voltages
    /// and summary; the batches are apart): what reading it will cost.
    pub fn result_record_bytes(&self, who: &Identity, id: &str) -> Result<u64, ServiceError> {
        let status = self.status(who, id)?;
        self.store
            .result_record_bytes(id)?
            .ok_or_else(|| ServiceError::NotCompleted { id: id.into(), state: status.state })
    }

    /// What the service runs, its chip's limits, its queue and admin state (`/v1/board`).
    pub fn describe(&self) -> Result<ServiceDescription, StoreError> {
        let counts = self.store.counts(None)?;
        let count = |state| counts.get(&state).copied().unwrap_or(0);
        let running = [JobState::Mapping, JobState::Loading, JobState::Running, JobState::Reading];
        Ok(ServiceDescription {
            service: self.name.clone(),
            targets: self.routing.targets(),
            chip: ChipLimits {
                pes: s2_board::chip::PES_TOTAL as u32,
                user_pes: s2_board::chip::PES_USER as u32,
                sram_bytes_per_pe: s2_board::chip::SRAM_BYTES_PER_PE as u32,
            },
            queued: count(JobState::Queued),
            running: running.into_iter().map(count).sum(),
            runners: self.routing.describe(),
            admin: self.admin_state(),
        })
    }

    /// The lab as `who` may see it (`/v1/lab`): the service, the board's last hour by the
    /// minute, each runner's first queued jobs (another user's only as a place in the queue),
    /// and the board's recent faults. At most a second old.
    pub fn lab(&self, who: &Identity) -> Result<LabView, StoreError> {
        let mut cached = self.lab_view.lock().unwrap();
        let fresh = cached.as_ref().is_some_and(|(at, _)| at.elapsed() < LAB_VIEW_AGE);
        if !fresh {
            *cached = Some((std::time::Instant::now(), self.whole_lab()?));
        }
        let mut view = cached.as_ref().expect("just made").1.clone();
        drop(cached);
        for entry in &mut view.queue {
            let owner = entry.owner.take().unwrap_or_default();
            entry.mine = owner == who.user;
            if who.may_see(&owner) {
                entry.owner = Some(owner);
            } else {
                entry.id = None;
            }
        }
        Ok(view)
    }

    /// The lab with every queued job's id and owner.
    fn whole_lab(&self) -> Result<LabView, StoreError> {
        let utilisation =
            if self.routing.serves(Target::Board) { self.store.board_busy(60_000, 60)? } else { Vec::new() };
        let mut queue = Vec::new();
        // Workers that take the same targets (a simulation service's) share one queue: it is
        // listed once.
        let mut listed: Vec<(Target, Vec<Target>)> = Vec::new();
        for index in 0..self.routing.len() {
            let runner = self.routing.runner(index).target();
            let takes = self.routing.takes(index);
            if listed.iter().any(|(target, seen)| *target == runner && *seen == takes) {
                continue;
            }
            let order = self.scheduler.order(&self.store, &takes)?;
            listed.push((runner, takes));
            let (mean, running_for) = self.store.run_times(runner)?;
            for (k, job) in order.into_iter().take(LAB_QUEUE_ENTRIES).enumerate() {
                queue.push(QueueEntry {
                    runner,
                    position: k as u32 + 1,
                    mine: false,
                    id: Some(job.id),
                    owner: Some(job.owner),
                    priority: job.priority,
                    live: job.live,
                    eta_ms: eta(mean, running_for, k),
                });
            }
        }
        let faults = if self.routing.serves(Target::Board) { self.routing.health().recent_faults } else { Vec::new() };
        let members = self.store.members()?;
        Ok(LabView { at_ms: now_ms(), service: self.describe()?, utilisation, queue, faults, members })
    }

    /// Job `id`'s spec, for its owner or an admin.
    pub fn spec(&self, who: &Identity, id: &str) -> Result<Job, ServiceError> {
        self.status(who, id)?;
        self.store.spec(id)?.ok_or_else(|| ServiceError::NotFound(id.into()))
    }

    /// Each owner's board time over the last hour and day and queued jobs (admins only).
    pub fn usage(&self, who: &Identity) -> Result<Vec<OwnerUsage>, ServiceError> {
        if !who.is_admin() {
            return Err(ServiceError::Forbidden("the usage per owner".into()));
        }
        let now = now_ms();
        let hour = self.store.usage_since(now.saturating_sub(3_600_000))?;
        let day = self.store.usage_since(now.saturating_sub(86_400_000))?;
        let mut usage: std::collections::BTreeMap<String, OwnerUsage> = Default::default();
        fn entry<'a>(usage: &'a mut std::collections::BTreeMap<String, OwnerUsage>, owner: &str) -> &'a mut OwnerUsage {
            usage.entry(owner.to_string()).or_insert_with(|| OwnerUsage {
                owner: owner.to_string(),
                board_ms_hour: 0,
                board_ms_day: 0,
                queued: 0,
            })
        }
        for (owner, ms) in &day {
            entry(&mut usage, owner).board_ms_day = *ms;
        }
        for (owner, ms) in &hour {
            entry(&mut usage, owner).board_ms_hour = *ms;
        }
        for job in self.store.queued(&[Target::Board, Target::Sim, Target::Any])? {
            entry(&mut usage, &job.owner).queued += 1;
        }
        Ok(usage.into_values().collect())
    }

    /// Whether some runner takes `target`.
    pub fn serves(&self, target: Target) -> bool {
        self.routing.serves(target)
    }

    /// Whether a service of the lab heard from lately takes `target` (this one, or another
    /// sharing its store).
    fn lab_serves(&self, target: Target) -> Result<bool, StoreError> {
        let takes = |m: &s2_proto::service::LabMember| match target {
            Target::OnBoard(name) => m.name == name.as_str() && m.serves.contains(&Target::Board),
            target => m.serves.contains(&target),
        };
        Ok(self.store.members()?.iter().any(|m| m.state != s2_proto::service::MemberState::Silent && takes(m)))
    }

    /// This service's state as the lab sees it, and its running jobs.
    pub(crate) fn member_state(&self) -> (s2_proto::service::MemberState, u32) {
        use s2_proto::service::MemberState;
        let running = self.cancels.lock().unwrap().len() as u32;
        let state = if self.routing.quarantined() {
            MemberState::Quarantined
        } else if self.paused.load(Ordering::SeqCst) {
            MemberState::Paused
        } else if self.draining.load(Ordering::SeqCst) {
            MemberState::Draining
        } else if running > 0 {
            MemberState::Running
        } else {
            MemberState::Idle
        };
        (state, running)
    }

    pub(crate) fn wake_workers(&self) {
        let (lock, condvar) = &self.work;
        *lock.lock().unwrap() += 1;
        condvar.notify_all();
    }

    /// A job's state changed: tell its followers and the publisher its status.
    pub(crate) fn job_changed(&self, id: &str) {
        // A status costs store reads (and, while queued, the scheduler's order): only for listeners.
        if !self.events.heard(id) {
            return;
        }
        match self.status_of(id) {
            Ok(Some(status)) => {
                let owner = status.owner.clone();
                let encoding = status.publication_encoding;
                self.events.publish(JobRef { owner: &owner, id, encoding }, JobEvent::Status(Arc::new(status)));
            }
            Ok(None) => {}
            Err(error) => tracing::error!(%error, "reading a status to publish"),
        }
    }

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
        let target = self.routing.target_of(submission)?;
        let owner = if who.is_admin() && !submission.owner.is_empty() { &submission.owner } else { &who.user };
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
        validate(job, &self.limits).map_err(ServiceError::Invalid)?;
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
            }) {
                Err(StoreError::DuplicateId(_)) => continue,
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
        self.status_of(&id)?.ok_or(ServiceError::NotFound(id))
    }

    /// Map `request`'s job onto its board (by default this service's) without running it: where
    /// its populations would sit and what memory they would take, or which does not fit. The
    /// job passes the limits of a submission first, which bound the mapper's work.
    pub fn map(&self, request: &MapRequest) -> Result<MappingReport, ServiceError> {
        let own = (0..self.routing.len()).find_map(|index| self.routing.runner(index).map_options());
        let options = match (&request.board, own) {
            (Some(name), own) => {
                let board = BoardKind::parse(name).map_err(|e| ServiceError::BadBoard(e.to_string()))?;
                MapOptions { board, ..own.filter(|o| o.board == board).unwrap_or_default() }
            }
            (None, Some(own)) => own,
            (None, None) => {
                return Err(ServiceError::BadBoard("this service has no board: name one (1, 2x2 or 48)".into()))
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

    /// Carry out an admin action (admins only) and return the resulting state.
    pub fn admin(&self, who: &Identity, action: AdminAction) -> Result<AdminState, ServiceError> {
        if !who.is_admin() {
            return Err(ServiceError::Forbidden(format!("admin action {}", action.name())));
        }
        match action {
            AdminAction::State => {}
            AdminAction::Pause => {
                // No worker is between its pause check and its claim once this is set.
                let _closed = self.claim_gate.write().unwrap_or_else(|poisoned| poisoned.into_inner());
                self.paused.store(true, Ordering::SeqCst);
            }
            AdminAction::Resume => {
                self.paused.store(false, Ordering::SeqCst);
                self.draining.store(false, Ordering::SeqCst);
            }
            AdminAction::Drain => self.draining.store(true, Ordering::SeqCst),
            AdminAction::Quarantine => self.routing.quarantine(&who.user),
            AdminAction::Release => self.routing.release(),
        }
        // The state the action made, before the workers it wakes change it again.
        let state = self.admin_state();
        if action != AdminAction::State {
            tracing::warn!(by = %who.user, action = action.name(), "admin action");
            self.wake_workers();
        }
        Ok(state)
    }

    /// Whether the queue runs and takes submissions, and the board's health.
    pub fn admin_state(&self) -> AdminState {
        let health = self.routing.health();
        AdminState {
            paused: self.paused.load(Ordering::SeqCst),
            draining: self.draining.load(Ordering::SeqCst),
            quarantined: health.quarantine_reason.is_some(),
            consecutive_faults: health.consecutive_faults,
            quarantine_after: health.quarantine_after,
            quarantine_reason: health.quarantine_reason,
        }
    }

    /// The Prometheus exposition of the service's metrics; queued jobs per owner only with
    /// `owners` (for admins: owner names are not for every monitoring system).
    pub fn metrics_text(&self, owners: bool) -> Result<String, StoreError> {
        let counts = self.store.counts(None)?;
        let mut queued: std::collections::BTreeMap<String, usize> = Default::default();
        if owners {
            for job in self.store.queued(&[Target::Board, Target::Sim, Target::Any])? {
                *queued.entry(job.owner).or_default() += 1;
            }
        }
        let board = if self.routing.serves(Target::Board) {
            let window = crate::metrics::UTILISATION_WINDOW.as_millis() as u64;
            let busy_ms: u64 = self.store.usage_since(now_ms().saturating_sub(window))?.values().sum();
            Some(((busy_ms as f64 / window as f64).min(1.0), self.routing.quarantined()))
        } else {
            None
        };
        let members = self.store.members()?;
        Ok(self.metrics.render(&ServiceView { counts: &counts, queued: &queued, board, members: &members }))
    }
}

/// The wait before the job `ahead` places from the front of a queue starts: the rest of the
/// running job and `ahead` mean run times (`None` without recent run times).
/// A random 16-bit number: where a service's job counter starts.
fn random_u16() -> u16 {
    let mut bytes = [0u8; 2];
    getrandom::getrandom(&mut bytes).expect("the operating system's random generator");
    u16::from_le_bytes(bytes)
}

fn eta(mean_ms: Option<u64>, running_for_ms: Option<u64>, ahead: usize) -> Option<u64> {
    mean_ms.map(|m| m * ahead as u64 + running_for_ms.map_or(0, |r| m.saturating_sub(r)))
}

/// Refuse live settings the job cannot honour, naming the field.
/// Largest sequence generator a live job may steer by its design (`live.seqgen`).
pub(crate) const MAX_LIVE_SEQGEN_NODES: u32 = 1024;

/// A submission's SHA-256, in hex: what an idempotency key is checked against.
fn submission_hash(submission: &Submission) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(s2_proto::codec::to_postcard(submission)).iter().map(|b| format!("{b:02x}")).collect()
}

fn check_live(job: &Job, live: &Live) -> Result<(), ServiceError> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::progress::Progress;
    use crate::runner::{RunFailure, Runner, SimRunner};
    use s2_proto::codec;
    use std::time::Instant;

    fn job() -> Job {
        codec::job_from_json(include_str!("../../../examples/self_exciting.json")).unwrap()
    }

    fn submission(target: Target, job: Job) -> Submission {
        Submission::new(target, job)
    }

    fn sim_service(quotas: Quotas) -> Arc<Service> {
        let store = Store::open(std::path::Path::new(":memory:")).unwrap();
        let runner: Arc<dyn Runner> = Arc::new(SimRunner);
        Service::with("test", store, vec![(runner, vec![Target::Sim])], Settings { quotas, ..Settings::default() })
    }

    #[test]
    fn the_lab_lists_each_queued_job_once_however_many_workers_take_it() {
        let store = Store::open(std::path::Path::new(":memory:")).unwrap();
        let workers: Vec<(Arc<dyn Runner>, Vec<Target>)> =
            (0..3).map(|_| (Arc::new(SimRunner) as Arc<dyn Runner>, vec![Target::Sim])).collect();
        let service = Service::with("test", store, workers, Settings::default());
        let ada = Identity::user("ada");
        let ids: Vec<String> =
            (0..2).map(|_| service.submit(&ada, &submission(Target::Sim, job())).unwrap().id).collect();
        let listed: Vec<_> =
            service.lab(&ada).unwrap().queue.into_iter().map(|q| (q.position, q.id.unwrap())).collect();
        assert_eq!(listed, [(1, ids[0].clone()), (2, ids[1].clone())]);
    }

    #[test]
    fn the_lab_lists_a_bounded_queue_and_hides_other_users_jobs() {
        let service = sim_service(Quotas::default());
        service.admin(&Identity::admin("root"), AdminAction::Pause).unwrap();
        let (ada, bob) = (Identity::user("ada"), Identity::user("bob"));
        let mine = service.submit(&ada, &submission(Target::Sim, job())).unwrap();
        for _ in 0..LAB_QUEUE_ENTRIES + 10 {
            service.submit(&bob, &submission(Target::Sim, job())).unwrap();
        }
        let view = service.lab(&ada).unwrap();
        assert_eq!(view.queue.len(), LAB_QUEUE_ENTRIES, "at most {LAB_QUEUE_ENTRIES} per runner");
        assert_eq!(view.service.queued, LAB_QUEUE_ENTRIES + 11, "the count is whole");
        let first = &view.queue[0];
        assert_eq!((first.position, first.mine, first.id.as_deref()), (1, true, Some(mine.id.as_str())));
        assert!(
            view.queue[1..].iter().all(|q| !q.mine && q.id.is_none() && q.owner.is_none()),
            "bob's jobs are places"
        );
        assert!(view.utilisation.is_empty() && view.faults.is_empty(), "no board");
        let admin = service.lab(&Identity::admin("root")).unwrap();
        assert!(admin.queue.iter().all(|q| q.id.is_some() && q.owner.is_some()), "an admin sees every job");
    }

    #[test]
    fn a_live_sequence_generator_too_large_to_tune_at_its_start_is_refused() {
        let job = s2_proto::codec::job_from_json(include_str!("../../../examples/wta5.json")).unwrap();
        let mut spec = s2_engine::seqgen::SeqGenParams::default().design;
        spec.nodes = MAX_LIVE_SEQGEN_NODES + 1;
        let live = Live { tick_us: Some(1000), lease_ms: 1000, seqgen: Some(spec) };
        let error = check_live(&job, &live).unwrap_err();
        assert!(error.to_string().contains("live.seqgen.nodes: 1025 nodes"), "{error}");
    }

    #[test]
    fn quotas_refuse_with_the_quota_named() {
        let quotas = Quotas { max_queued_per_user: Some(2), max_steps_per_job: Some(100), ..Quotas::default() };
        // Not started: submitted jobs stay queued.
        let service = sim_service(quotas);
        let (ada, bob) = (Identity::user("ada"), Identity::user("bob"));
        let first = service.submit(&ada, &submission(Target::Sim, job())).unwrap();
        service.submit(&ada, &submission(Target::Sim, job())).unwrap();
        let error = service.submit(&ada, &submission(Target::Sim, job())).unwrap_err();
        assert!(matches!(error, ServiceError::Quota { quota: "max_queued_per_user", .. }), "{error}");
        assert_eq!(error.api().field.as_deref(), Some("max_queued_per_user"));
        // The quota refills as queued jobs leave the queue.
        service.cancel(&ada, &first.id).unwrap();
        service.submit(&ada, &submission(Target::Sim, job())).unwrap();
        service.submit(&bob, &submission(Target::Sim, job())).unwrap();
        let mut long = job();
        long.run.steps = 101;
        let error = service.submit(&bob, &submission(Target::Sim, long)).unwrap_err().to_string();
        assert!(error.starts_with("max_steps_per_job exceeded: the job has 101 steps"), "{error}");
    }

    #[test]
    fn users_reach_only_their_own_jobs_and_admins_all() {
        let service = sim_service(Quotas::default());
        let (ada, bob, root) = (Identity::user("ada"), Identity::user("bob"), Identity::admin("root"));
        let mut claimed = submission(Target::Sim, job());
        claimed.owner = "bob".into();
        // A user cannot submit in someone else's name; an admin can.
        let id = service.submit(&ada, &claimed).unwrap().id;
        assert_eq!(service.status(&ada, &id).unwrap().owner, "ada");
        assert_eq!(service.submit(&root, &claimed).unwrap().owner, "bob");
        for refused in [
            service.status(&bob, &id).unwrap_err(),
            service.cancel(&bob, &id).unwrap_err(),
            service.batches(&bob, &id, 0, |_| {}).unwrap_err(),
            service.result(&bob, &id).unwrap_err(),
        ] {
            assert_eq!(refused.api().code, "not_found", "{refused}");
            assert_eq!(refused.to_string(), format!("no job {id}"));
        }
        assert_eq!(
            service.list(&bob, Some("ada"), None).unwrap().iter().map(|j| &j.owner).collect::<Vec<_>>(),
            ["bob"]
        );
        assert_eq!(service.list(&root, None, None).unwrap().len(), 2);
        assert_eq!(service.list(&root, Some("ada"), None).unwrap().len(), 1);
        assert_eq!(service.cancel(&root, &id).unwrap().state, JobState::Cancelled);
        let error = service.admin(&ada, AdminAction::Pause).unwrap_err();
        assert_eq!(
            (error.api().code.as_str(), error.to_string().as_str()),
            ("forbidden", "admin action pause needs the admin role")
        );
    }

    #[test]
    fn drain_refuses_submissions_and_pause_holds_the_queue() {
        let service = sim_service(Quotas::default());
        let (ada, root) = (Identity::user("ada"), Identity::admin("root"));
        service.start().unwrap();
        assert!(service.admin(&root, AdminAction::Pause).unwrap().paused);
        let id = service.submit(&ada, &submission(Target::Sim, job())).unwrap().id;
        std::thread::sleep(Duration::from_millis(300));
        assert_eq!(service.status(&ada, &id).unwrap().state, JobState::Queued);
        assert!(service.admin(&root, AdminAction::Drain).unwrap().draining);
        assert_eq!(service.submit(&ada, &submission(Target::Sim, job())).unwrap_err().api().code, "draining");
        let state = service.admin(&root, AdminAction::Resume).unwrap();
        assert!(!state.paused && !state.draining);
        let deadline = Instant::now() + Duration::from_secs(10);
        while service.status(&ada, &id).unwrap().state != JobState::Completed {
            assert!(Instant::now() < deadline, "the resumed queue did not run the job");
            std::thread::sleep(Duration::from_millis(20));
        }
        service.stop();
    }

    #[test]
    fn the_retention_deletes_ended_unpinned_jobs_by_age_and_by_their_owners_store_quota() {
        let ada = Identity::user("ada");
        let ended = |quotas: Quotas, retention: Option<Duration>| {
            let store = Store::open(std::path::Path::new(":memory:")).unwrap();
            let runner: Arc<dyn Runner> = Arc::new(SimRunner);
            let settings = Settings { quotas, retention, ..Settings::default() };
            let service = Service::with("test", store, vec![(runner, vec![Target::Sim])], settings);
            service.start().unwrap();
            let ids: Vec<String> =
                (0..3).map(|_| service.submit(&ada, &submission(Target::Sim, job())).unwrap().id).collect();
            // Pinned before it ends: the service's own retention pass may come at any time after.
            service.pin(&ada, &ids[0], true).unwrap();
            let deadline = Instant::now() + Duration::from_secs(10);
            let ended = |id: &String| service.status(&ada, id).map_or(true, |s| s.state == JobState::Completed);
            while !ids.iter().all(ended) {
                assert!(Instant::now() < deadline, "the jobs did not run");
                std::thread::sleep(Duration::from_millis(20));
            }
            // Past the millisecond the last one ended in: a retention of nothing then takes it.
            std::thread::sleep(Duration::from_millis(5));
            (service, ids)
        };
        let gone = |service: &Service, id: &str| service.status(&ada, id).is_err();

        // By age: everything ended is past a retention of nothing, but the pinned job.
        let (service, ids) = ended(Quotas::default(), Some(Duration::ZERO));
        // The service's retention loop may have got there first (on a loaded machine its first
        // pass can come after the jobs ended): either way the unpinned jobs are gone.
        assert!(service.compact().unwrap() <= 2);
        assert!(!gone(&service, &ids[0]) && gone(&service, &ids[1]) && gone(&service, &ids[2]));
        assert!(service.result(&ada, &ids[0]).is_ok(), "the pinned job keeps its result");
        service.stop();

        // By store use: kept for ever, but room for one job only; the newest unpinned stays.
        let (service, ids) = ended(Quotas::default(), None);
        let newest = service.store.expired(0, |_| u64::MAX, 64).unwrap();
        assert!(newest.is_empty(), "nothing is past a retention of for ever: {newest:?}");
        let one_job = service.store.bytes_of("ada").unwrap() / 3;
        let doomed = service.store.expired(0, |_| one_job + one_job / 2, 64).unwrap();
        assert_eq!(doomed, [ids[1].clone()], "the oldest unpinned goes first; the pinned one stays");
        for id in &doomed {
            service.store.delete(id).unwrap();
        }
        assert!(!gone(&service, &ids[0]) && gone(&service, &ids[1]) && !gone(&service, &ids[2]));
        // Nothing is left to delete.
        assert_eq!(service.compact().unwrap(), 0);
        service.stop();
    }

    /// A board whose every run faults.
    struct FaultyBoard;

    impl Runner for FaultyBoard {
        fn target(&self) -> Target {
            Target::Board
        }
        fn run(&self, _: &s2_proto::ValidJob, _: &mut dyn Progress) -> Result<s2_proto::RunResult, RunFailure> {
            Err(RunFailure::BoardFault("no answer from the board".into()))
        }
    }

    /// A service with a board that never answers (board and any jobs) and the CPU twin (sim).
    fn faulty_board_and_sim(settings: Settings) -> Arc<Service> {
        let store = Store::open(std::path::Path::new(":memory:")).unwrap();
        let board: Arc<dyn Runner> = Arc::new(FaultyBoard);
        let sim: Arc<dyn Runner> = Arc::new(SimRunner);
        let runners = vec![(board, vec![Target::Board, Target::Any]), (sim, vec![Target::Sim])];
        Service::with("test", store, runners, settings)
    }

    #[test]
    fn faults_in_a_row_quarantine_the_board_and_any_jobs_go_to_the_cpu_twin() {
        let service = faulty_board_and_sim(Settings { quarantine_after: 2, ..Settings::default() });
        let (ada, root) = (Identity::user("ada"), Identity::admin("root"));
        service.start().unwrap();
        let any = service.submit(&ada, &submission(Target::Any, job())).unwrap().id;
        let deadline = Instant::now() + Duration::from_secs(10);
        let done = loop {
            let status = service.status(&ada, &any).unwrap();
            if status.state.is_terminal() {
                break status;
            }
            assert!(Instant::now() < deadline, "the job did not end: {status:?}");
            std::thread::sleep(Duration::from_millis(20));
        };
        // Two faulty board attempts, then the CPU twin ran it.
        assert_eq!((done.state, done.runs_on, done.attempts), (JobState::Completed, Some(Target::Sim), 3), "{done:?}");
        let state = service.admin(&root, AdminAction::State).unwrap();
        assert!(state.quarantined && state.consecutive_faults == 2, "{state:?}");
        assert!(state.quarantine_reason.unwrap().contains("no answer from the board"));
        // A job for the board itself waits for the release.
        let board_job = service.submit(&ada, &submission(Target::Board, job())).unwrap().id;
        std::thread::sleep(Duration::from_millis(300));
        assert_eq!(service.status(&ada, &board_job).unwrap().state, JobState::Queued);
        assert_eq!(service.describe().unwrap().runners[0].takes, []);
        assert!(!service.admin(&root, AdminAction::Release).unwrap().quarantined);
        // Released, the (still faulty) board takes the waiting job again.
        let deadline = Instant::now() + Duration::from_secs(10);
        while service.status(&ada, &board_job).unwrap().attempts == 0 {
            assert!(Instant::now() < deadline, "the released board took no job");
            std::thread::sleep(Duration::from_millis(10));
        }
        service.stop();
    }

    #[test]
    fn a_live_job_queued_before_a_restart_takes_inputs_while_it_waits() {
        let path = std::env::temp_dir().join(format!("s2-restart-live-{}.sqlite", std::process::id()));
        let _ = std::fs::remove_file(&path);
        let (ada, root) = (Identity::user("ada"), Identity::admin("root"));
        let runners = || -> Vec<RunnerTargets> { vec![(Arc::new(SimRunner), vec![Target::Sim])] };
        let live = Submission { live: Some(Live::default()), ..submission(Target::Sim, job()) };
        let id = {
            let before = Service::new("test", Store::open(&path).unwrap(), runners());
            before.submit(&ada, &live).unwrap().id
        };
        let after = Service::new("test", Store::open(&path).unwrap(), runners());
        after.admin(&root, AdminAction::Pause).unwrap();
        after.start().unwrap();
        let message = LiveMessage { seq: 0, step: None, input: s2_proto::live::LiveInput::KeepAlive };
        after.live_input(&ada, &id, message).unwrap();
        after.stop();
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn live_jobs_go_to_the_runner_that_runs_them() {
        let service = faulty_board_and_sim(Settings::default());
        let ada = Identity::user("ada");
        let live = |target| Submission { live: Some(Live::default()), ..submission(target, job()) };
        assert_eq!(service.submit(&ada, &live(Target::Any)).unwrap().target, Target::Sim);
        assert_eq!(service.submit(&ada, &live(Target::Sim)).unwrap().target, Target::Sim);
        let error = service.submit(&ada, &live(Target::Board)).unwrap_err().api();
        assert_eq!((error.code.as_str(), error.field.as_deref()), ("wrong_target", Some("target")));
        assert!(error.message.contains("target sim or any"), "{}", error.message);
        // Batch jobs are untouched.
        assert_eq!(service.submit(&ada, &submission(Target::Any, job())).unwrap().target, Target::Any);
    }
}
