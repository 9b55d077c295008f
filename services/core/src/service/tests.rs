//! The service's rules as one process sees them: the lab view, quotas, owners, admin actions,
//! retention, the board's quarantine and live jobs.

use super::submit::check_live;
use super::*;
use crate::progress::Progress;
use crate::runner::{RunFailure, Runner, SimRunner};
use s2_proto::codec;
use std::time::Instant;

fn job() -> Job {
    codec::job_from_json(include_str!("../../../../examples/self_exciting.json")).unwrap()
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
    let ids: Vec<String> = (0..2).map(|_| service.submit(&ada, &submission(Target::Sim, job())).unwrap().id).collect();
    let listed: Vec<_> = service.lab(&ada).unwrap().queue.into_iter().map(|q| (q.position, q.id.unwrap())).collect();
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
    assert!(view.queue[1..].iter().all(|q| !q.mine && q.id.is_none() && q.owner.is_none()), "bob's jobs are places");
    assert!(view.utilisation.is_empty() && view.faults.is_empty(), "no board");
    let admin = service.lab(&Identity::admin("root")).unwrap();
    assert!(admin.queue.iter().all(|q| q.id.is_some() && q.owner.is_some()), "an admin sees every job");
}

#[test]
fn a_live_sequence_generator_too_large_to_tune_at_its_start_is_refused() {
    let job = s2_proto::codec::job_from_json(include_str!("../../../../examples/wta5.json")).unwrap();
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
    assert_eq!(service.list(&bob, Some("ada"), None).unwrap().iter().map(|j| &j.owner).collect::<Vec<_>>(), ["bob"]);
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
