//! Sessions as one service sees them: a held runner that other users' jobs wait behind, runs
//! that start at once and equal the same jobs run alone, the deadlines that close a session,
//! who may use and close one, and the bounds on opening.

use super::*;
use crate::runner::{Runner, SimRunner};
use s2_proto::codec;
use s2_proto::service::{ErrorCode, SessionEnd, SessionRequest, SessionState, SessionStatus};
use std::time::Instant;

fn wta() -> Job {
    codec::job_from_json(include_str!("../../../../examples/wta5.json")).unwrap()
}

fn started(quotas: Quotas) -> Arc<Service> {
    started_with(Settings { quotas, ..Settings::default() })
}

fn started_with(settings: Settings) -> Arc<Service> {
    let store = Store::open(std::path::Path::new(":memory:")).unwrap();
    let runner: Arc<dyn Runner> = Arc::new(SimRunner);
    let service = Service::with("test", store, vec![(runner, vec![Target::Sim])], settings);
    service.start().unwrap();
    service
}

fn until(what: &str, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while !done() {
        assert!(Instant::now() < deadline, "timed out waiting until {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn sim_session(idle_ms: u64, limit_ms: Option<u64>) -> SessionRequest {
    SessionRequest { target: Target::Sim, idle_ms: Some(idle_ms), limit_ms, priority: 0 }
}

fn opened(service: &Service, who: &Identity, request: &SessionRequest) -> SessionStatus {
    let id = service.open_session(who, request).unwrap().id;
    until("the session opens", || service.session_status(who, &id).unwrap().state == SessionState::Open);
    service.session_status(who, &id).unwrap()
}

fn in_session(session: &str, job: Job) -> Submission {
    Submission { session: Some(session.to_string()), ..Submission::new(Target::Sim, job) }
}

fn ended(service: &Service, who: &Identity, id: &str) -> JobStatus {
    until("the job ends", || service.status(who, id).unwrap().state.is_terminal());
    service.status(who, id).unwrap()
}

#[test]
fn a_session_holds_its_runner_and_its_runs_start_at_once_each_the_same_as_the_job_run_alone() {
    let service = started(Quotas::DEFAULT_OUTPUT);
    let (ada, bob) = (Identity::user("ada"), Identity::user("bob"));
    let session = opened(&service, &ada, &sim_session(10_000, None));
    assert_eq!((session.runs_on, session.ended), (Some(Target::Sim), None));
    // Bob's job waits behind the held runner; Ada's runs go past it, one after another.
    let waiting = service.submit(&bob, &Submission::new(Target::Sim, wta())).unwrap().id;
    let jobs: Vec<Job> = (0..3)
        .map(|k| {
            let mut job = wta();
            job.run.steps = 100 + 50 * k;
            job
        })
        .collect();
    let runs: Vec<String> =
        jobs.iter().map(|job| service.submit(&ada, &in_session(&session.id, job.clone())).unwrap().id).collect();
    for run in &runs {
        assert_eq!(ended(&service, &ada, run).state, JobState::Completed);
    }
    assert_eq!(service.status(&bob, &waiting).unwrap().state, JobState::Queued, "bob's job waits for the runner");
    let held = service.session_status(&ada, &session.id).unwrap();
    assert_eq!(held.runs, 3);
    assert!(held.held_ms >= held.run_ms, "{held:?}");
    // Closed, the runner goes to Bob's job; then each run equals its job run alone.
    service.close_session(&ada, &session.id).unwrap();
    until("the session closes", || service.session_status(&ada, &session.id).unwrap().state == SessionState::Closed);
    assert_eq!(service.session_status(&ada, &session.id).unwrap().ended, Some(SessionEnd::Closed));
    assert_eq!(ended(&service, &bob, &waiting).state, JobState::Completed);
    for (run, job) in runs.iter().zip(&jobs) {
        let alone = service.submit(&ada, &Submission::new(Target::Sim, job.clone())).unwrap().id;
        assert_eq!(ended(&service, &ada, &alone).state, JobState::Completed);
        let (in_session, by_itself) = (service.result(&ada, run).unwrap(), service.result(&ada, &alone).unwrap());
        assert_eq!(in_session.batches, by_itself.batches);
        assert_eq!(in_session.voltages, by_itself.voltages);
    }
    let refused = service.submit(&ada, &in_session(&session.id, wta())).unwrap_err().api();
    assert_eq!((refused.code, refused.field.as_deref()), (ErrorCode::AlreadyEnded, Some("session")));
    service.stop();
}

#[test]
fn a_session_closes_at_its_idle_timeout_or_its_time_limit_and_its_queued_runs_are_cancelled() {
    let service = started(Quotas::DEFAULT_OUTPUT);
    let ada = Identity::user("ada");
    let idle = opened(&service, &ada, &sim_session(200, None));
    until("the idle session closes", || service.session_status(&ada, &idle.id).unwrap().state == SessionState::Closed);
    let closed = service.session_status(&ada, &idle.id).unwrap();
    assert_eq!(closed.ended, Some(SessionEnd::Idle));
    assert!((200..5_000).contains(&closed.held_ms), "{closed:?}");
    // A limit reached while runs wait: the run under way completes, those after it are cancelled.
    // Thirty runs of 51 million neuron updates each: more than a 100 ms limit holds, whatever
    // the build's speed.
    let limited = opened(&service, &ada, &sim_session(100, Some(100)));
    let mut long = s2_engine::testgen::always_firing(256, 200_000, 10_000, false);
    long.name = "long".into();
    let runs: Vec<String> =
        (0..30).map(|_| service.submit(&ada, &in_session(&limited.id, long.clone())).unwrap().id).collect();
    until("the limited session closes", || {
        service.session_status(&ada, &limited.id).unwrap().state == SessionState::Closed
    });
    assert_eq!(service.session_status(&ada, &limited.id).unwrap().ended, Some(SessionEnd::Limit));
    let states: Vec<(JobState, Option<Reason>)> = runs
        .iter()
        .map(|run| {
            let status = ended(&service, &ada, run);
            (status.state, status.reason)
        })
        .collect();
    assert_eq!(states[0], (JobState::Completed, None), "{states:?}");
    assert_eq!(states[29], (JobState::Cancelled, Some(Reason::SessionClosed)), "{states:?}");
    let ended_as = |state| states.iter().filter(|(s, _)| *s == state).count();
    assert_eq!(ended_as(JobState::Completed) + ended_as(JobState::Cancelled), 30, "{states:?}");
    service.stop();
}

#[test]
fn only_its_owner_runs_in_a_session_another_user_cannot_see_it_and_an_admin_ends_it() {
    let service = started(Quotas::DEFAULT_OUTPUT);
    let (ada, bob, root) = (Identity::user("ada"), Identity::user("bob"), Identity::admin("root"));
    let session = opened(&service, &ada, &sim_session(10_000, None));
    let refused = service.submit(&bob, &in_session(&session.id, wta())).unwrap_err().api();
    assert_eq!((refused.code, refused.field.as_deref()), (ErrorCode::NotFound, Some("session")));
    assert_eq!(service.session_status(&bob, &session.id).unwrap_err().api().code, ErrorCode::NotFound);
    assert_eq!(service.close_session(&bob, &session.id).unwrap_err().api().code, ErrorCode::NotFound);
    assert!(service.list_sessions(&bob, true).unwrap().is_empty());
    let live =
        Submission { live: Some(Live { lease_ms: 1000, ..Default::default() }), ..in_session(&session.id, wta()) };
    assert_eq!(service.submit(&ada, &live).unwrap_err().api().code, ErrorCode::InvalidJob);
    assert_eq!(service.list_sessions(&root, false).unwrap().len(), 1, "an admin sees every session");
    service.close_session(&root, &session.id).unwrap();
    until("the session ends", || service.session_status(&ada, &session.id).unwrap().state == SessionState::Closed);
    assert_eq!(service.session_status(&ada, &session.id).unwrap().ended, Some(SessionEnd::Ended));
    service.stop();
}

#[test]
fn opening_is_bounded_by_the_sessions_per_user_and_the_longest_time_limit() {
    let quotas = Quotas { max_sessions_per_user: Some(1), max_session_ms: Some(60_000), ..Quotas::DEFAULT_OUTPUT };
    let service = started(quotas);
    let ada = Identity::user("ada");
    let field_of = |request: &SessionRequest| {
        let error = service.open_session(&ada, request).unwrap_err().api();
        (error.code, error.field)
    };
    assert_eq!(field_of(&sim_session(1000, Some(60_001))), (ErrorCode::BadRequest, Some("limit_ms".into())));
    assert_eq!(field_of(&sim_session(5000, Some(4000))), (ErrorCode::BadRequest, Some("idle_ms".into())));
    assert_eq!(field_of(&sim_session(10, None)), (ErrorCode::BadRequest, Some("idle_ms".into())));
    let board = SessionRequest { target: Target::Board, ..sim_session(1000, None) };
    assert_eq!(field_of(&board), (ErrorCode::WrongTarget, Some("target".into())));
    let first = service.open_session(&ada, &sim_session(1000, None)).unwrap();
    assert_eq!(first.limit_ms, 60_000, "the longest limit is the default");
    let error = service.open_session(&ada, &sim_session(1000, None)).unwrap_err().api();
    assert_eq!((error.code, error.field.as_deref()), (ErrorCode::QuotaExceeded, Some("max_sessions_per_user")));
    service.stop();
}

#[test]
fn the_lab_shows_every_session_its_owner_and_id_only_to_them_and_admins() {
    let service = started(Quotas::DEFAULT_OUTPUT);
    let (ada, bob, root) = (Identity::user("ada"), Identity::user("bob"), Identity::admin("root"));
    let session = opened(&service, &ada, &sim_session(10_000, Some(60_000)));
    // The view is at most a second old.
    std::thread::sleep(Duration::from_millis(1100));
    let seen = |who: &Identity| service.lab(who).unwrap().sessions;
    let (mine, theirs, all) = (seen(&ada), seen(&bob), seen(&root));
    assert_eq!((mine.len(), theirs.len(), all.len()), (1, 1, 1));
    assert!(mine[0].mine && mine[0].id.as_deref() == Some(session.id.as_str()));
    assert!(!theirs[0].mine && theirs[0].id.is_none() && theirs[0].owner.is_none(), "{theirs:?}");
    assert_eq!(all[0].owner.as_deref(), Some("ada"));
    assert_eq!((all[0].state, all[0].runner), (SessionState::Open, Target::Sim));
    assert_eq!(all[0].ends_by_ms, all[0].opened_ms.map(|opened| opened + 60_000));
    let text = service.metrics_text(false).unwrap();
    assert!(text.contains("s2_sessions{service=\"test\",state=\"open\"} 1"), "{text}");
    service.stop();
}

#[test]
fn where_configured_the_run_under_way_at_the_time_limit_is_cancelled() {
    let service = started_with(Settings { session_limit_cancels_run: true, ..Settings::default() });
    let ada = Identity::user("ada");
    let limited = opened(&service, &ada, &sim_session(300, Some(300)));
    let endless = s2_engine::testgen::always_firing(256, 10_000_000, 10_000, false);
    let run = service.submit(&ada, &in_session(&limited.id, endless)).unwrap().id;
    let status = ended(&service, &ada, &run);
    assert_eq!(status.state, JobState::Cancelled, "{status:?}");
    until("the session closes", || service.session_status(&ada, &limited.id).unwrap().state == SessionState::Closed);
    let closed = service.session_status(&ada, &limited.id).unwrap();
    assert_eq!(closed.ended, Some(SessionEnd::Limit));
    assert!(closed.held_ms < 5_000, "{closed:?}");
    service.stop();
}
