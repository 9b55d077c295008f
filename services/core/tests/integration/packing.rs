//! Several users' small jobs packed into one chip run by the board's worker: each completes
//! with its own result, bit for bit its CPU run, is billed its share of the board and can be
//! cancelled on its own; the job at the head of the queue is never held back for a longer one.

use s2_core::auth::Identity;
use s2_core::runner::{BoardRunner, Runner, SimRunner};
use s2_core::service::Service;
use s2_core::store::Store;
use s2_engine::seqgen::{design, SeqGenParams};
use s2_engine::{run, FastEngine};
use s2_proto::service::{JobState, Submission, Target};
use s2_proto::{Job, Limits, RunResult};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn seqgen(nodes: u32, steps: u32) -> Job {
    design(&SeqGenParams::sized(nodes, steps)).unwrap().job
}

fn on_cpu(job: &Job) -> RunResult {
    run(&mut FastEngine::new(&s2_proto::validate(job, &Limits::default()).unwrap()), job)
}

fn observable(result: &RunResult) -> impl PartialEq + std::fmt::Debug {
    let voltages: Vec<_> = result.voltages.iter().map(|t| (t.population.clone(), t.neuron, t.bits())).collect();
    (result.batches.clone(), voltages, result.summary.spike_counts.clone())
}

struct Lab {
    service: Arc<Service>,
    board: Arc<BoardRunner>,
    emulator: s2_board::server::EmulatorHandle,
}

/// A service with an emulated board, not started: what is submitted stays queued until `start`.
fn lab(packing: bool) -> Lab {
    lab_on(Store::open(std::path::Path::new(":memory:")).unwrap(), packing)
}

/// [`lab`] with its jobs in `store`.
fn lab_on(store: Store, packing: bool) -> Lab {
    lab_paced(store, packing, None)
}

/// [`lab_on`] with its board paced at `tick`.
fn lab_paced(store: Store, packing: bool, tick: Option<Duration>) -> Lab {
    let emulator = s2_board::server::spawn("127.0.0.1:0".parse().unwrap(), Default::default()).unwrap();
    let mut board = BoardRunner::new(emulator.addr(), s2_board::mapper::MapOptions::default(), tick);
    board.packing = packing;
    let board = Arc::new(board);
    let runners: Vec<(Arc<dyn Runner>, Vec<Target>)> =
        vec![(board.clone(), vec![Target::Board]), (Arc::new(SimRunner), vec![Target::Sim])];
    Lab { service: Service::new("packing", store, runners), board, emulator }
}

fn wait_until_ended(service: &Service, who: &Identity, id: &str) -> JobState {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let state = service.status(who, id).unwrap().state;
        if state.is_terminal() {
            return state;
        }
        assert!(Instant::now() < deadline, "job {id} still {state:?} after 60 s");
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn queued_small_jobs_of_several_users_share_chip_runs_and_each_gets_its_own_result() {
    let lab = lab(true);
    let users: Vec<Identity> = ["ada", "bob", "cy", "dee"].into_iter().map(Identity::user).collect();
    // Different sizes and lengths; the first (the head) is the longest, so all may join it.
    let jobs: Vec<Job> = (0..8).map(|k| seqgen(4 + 4 * (k % 3), 400 - 20 * k)).collect();
    let ids: Vec<(usize, String)> = jobs
        .iter()
        .enumerate()
        .map(|(k, job)| {
            let who = &users[k % users.len()];
            (k, lab.service.submit(who, &Submission::new(Target::Board, job.clone())).unwrap().id)
        })
        .collect();
    lab.service.start().unwrap();
    for (k, id) in &ids {
        let who = &users[k % users.len()];
        assert_eq!(wait_until_ended(&lab.service, who, id), JobState::Completed, "job {k}");
        let result = lab.service.result(who, id).unwrap();
        assert_eq!(observable(&result), observable(&on_cpu(&jobs[*k])), "job {k}");
        // Each job keeps its chip run's predicted time per tick, well within the default 1 ms.
        let chip = lab.service.status(who, id).unwrap().chip.expect("a board job's chip time");
        assert!(0.0 < chip.mean_us && chip.mean_us <= chip.worst_us && chip.overruns == 0, "{chip:?}");
        assert_eq!(chip.tick_us, 1000.0);
    }
    let metrics = lab.service.metrics_text(false).unwrap();
    assert!(metrics.contains("s2_board_predicted_tick_us_count"), "{metrics}");
    assert!(
        lab.board.chip_runs() < jobs.len() as u64 / 2,
        "{} chip runs for {} jobs",
        lab.board.chip_runs(),
        jobs.len()
    );
    // Billing by share: the owners together are billed about the runs' time, not once per job.
    let usage: u64 = lab.service.store.usage_since(0).unwrap().values().sum();
    let wall: u64 = ids
        .iter()
        .map(|(k, id)| {
            let status = lab.service.status(&users[k % users.len()], id).unwrap();
            let at = |state: JobState| status.history.iter().rev().find(|t| t.state == state).map(|t| t.at_ms);
            at(JobState::Completed).unwrap() - at(JobState::Mapping).unwrap()
        })
        .sum();
    assert!(usage * 2 < wall, "billed {usage} ms for {wall} ms of jobs' wall time in shared runs");
    lab.service.stop();
}

#[test]
fn a_job_longer_than_the_head_waits_for_its_own_run() {
    let lab = lab(true);
    let ada = Identity::user("ada");
    let head = lab.service.submit(&ada, &Submission::new(Target::Board, seqgen(8, 200))).unwrap().id;
    let longer = lab.service.submit(&ada, &Submission::new(Target::Board, seqgen(8, 5000))).unwrap().id;
    lab.service.start().unwrap();
    assert_eq!(wait_until_ended(&lab.service, &ada, &head), JobState::Completed);
    assert_eq!(wait_until_ended(&lab.service, &ada, &longer), JobState::Completed);
    assert_eq!(lab.board.chip_runs(), 2, "the longer job would have held the head back");
    lab.service.stop();
}

/// Ada's and Bob's copies of `job` submitted, the workers started, and both running (packed);
/// their ids.
fn two_running(lab: &Lab, job: &Job) -> (String, String) {
    let (ada, bob) = (Identity::user("ada"), Identity::user("bob"));
    let first = lab.service.submit(&ada, &Submission::new(Target::Board, job.clone())).unwrap().id;
    let second = lab.service.submit(&bob, &Submission::new(Target::Board, job.clone())).unwrap().id;
    lab.service.start().unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    while lab.service.status(&bob, &second).unwrap().state != JobState::Running {
        assert!(Instant::now() < deadline, "never ran");
        std::thread::sleep(Duration::from_millis(2));
    }
    (first, second)
}

#[test]
fn a_packed_job_cancelled_while_running_ends_cancelled_and_the_others_complete() {
    let lab = lab(true);
    let (ada, bob) = (Identity::user("ada"), Identity::user("bob"));
    // Long enough to be cancelled while the chip runs.
    let long = seqgen(64, 200_000);
    let (kept, cancelled) = two_running(&lab, &long);
    lab.service.cancel(&bob, &cancelled).unwrap();
    assert_eq!(wait_until_ended(&lab.service, &bob, &cancelled), JobState::Cancelled);
    assert_eq!(wait_until_ended(&lab.service, &ada, &kept), JobState::Completed);
    assert_eq!(lab.board.chip_runs(), 1, "both ran in one chip run");
    assert_eq!(observable(&lab.service.result(&ada, &kept).unwrap()), observable(&on_cpu(&long)));
    lab.service.stop();
}

/// The board stops answering until `who`'s job `id` has been claimed again after the fault.
fn fault_until_retried(lab: &Lab, who: &Identity, id: &str) {
    lab.emulator.mute(true);
    let deadline = Instant::now() + Duration::from_secs(30);
    while lab.service.status(who, id).unwrap().attempts < 2 {
        assert!(Instant::now() < deadline, "the fault was never noticed");
        std::thread::sleep(Duration::from_millis(5));
    }
    lab.emulator.mute(false);
}

#[test]
fn a_board_fault_in_a_packed_run_retries_each_job_by_its_own_attempts() {
    let lab = lab(true);
    let (ada, bob) = (Identity::user("ada"), Identity::user("bob"));
    let job = seqgen(16, 100_000);
    let (first, second) = two_running(&lab, &job);
    // The board stops answering mid-run: the host times out, both jobs go back to the queue.
    fault_until_retried(&lab, &ada, &first);
    for (who, id) in [(&ada, &first), (&bob, &second)] {
        assert_eq!(wait_until_ended(&lab.service, who, id), JobState::Completed);
        let status = lab.service.status(who, id).unwrap();
        assert_eq!(status.attempts, 2, "one failed attempt each, then a good one");
        assert_eq!(observable(&lab.service.result(who, id).unwrap()), observable(&on_cpu(&job)));
    }
    assert_eq!(lab.board.chip_runs(), 2, "both attempts were packed runs");
    lab.service.stop();
}

#[test]
fn a_packed_job_cancelled_before_a_fault_stays_cancelled() {
    let lab = lab(true);
    let (ada, bob) = (Identity::user("ada"), Identity::user("bob"));
    let job = seqgen(16, 100_000);
    let (kept, cancelled) = two_running(&lab, &job);
    lab.service.cancel(&bob, &cancelled).unwrap();
    fault_until_retried(&lab, &ada, &kept);
    assert_eq!(wait_until_ended(&lab.service, &bob, &cancelled), JobState::Cancelled);
    assert_eq!(lab.service.status(&bob, &cancelled).unwrap().attempts, 1, "not run again");
    assert_eq!(wait_until_ended(&lab.service, &ada, &kept), JobState::Completed);
    lab.service.stop();
}

#[test]
fn without_packing_every_job_has_a_chip_run_of_its_own() {
    let lab = lab(false);
    let ada = Identity::user("ada");
    let ids: Vec<String> =
        (0..3).map(|_| lab.service.submit(&ada, &Submission::new(Target::Board, seqgen(4, 100))).unwrap().id).collect();
    lab.service.start().unwrap();
    for id in &ids {
        assert_eq!(wait_until_ended(&lab.service, &ada, id), JobState::Completed);
    }
    assert_eq!(lab.board.chip_runs(), 3);
    lab.service.stop();
}

#[test]
fn the_jobs_of_a_packed_run_a_crash_interrupted_run_alone_and_a_second_crash_fails_only_the_job_it_hit() {
    let path = std::env::temp_dir().join(format!("s2-packing-crash-{}.sqlite", std::process::id()));
    let _ = std::fs::remove_file(&path);
    let store = Store::open(&path).unwrap();
    let job = seqgen(4, 300);
    let ids: Vec<String> = (0..4).map(|k| format!("packed-{k}")).collect();
    for id in &ids {
        store.submit(id, "ada", Target::Board, 0, &job).unwrap();
    }
    // The service stops (kill -9) while the four run packed in one chip run: each ran through a
    // crash, and none can be blamed for it yet.
    for id in &ids {
        store.claim_id(id, JobState::Mapping).unwrap().unwrap();
    }
    let first = store.requeue_interrupted(s2_core::runner::MAX_CRASHES).unwrap();
    assert_eq!(first.requeued, ids, "{first:?}");
    // Run again, the first of them runs alone — and the service stops again.
    store.claim_id(&ids[0], JobState::Mapping).unwrap().unwrap();
    let second = store.requeue_interrupted(s2_core::runner::MAX_CRASHES).unwrap();
    assert_eq!(second.failed, [ids[0].clone()], "the job running alone at the second crash is its cause");
    // The others are not: each runs in a chip run of its own and completes.
    let lab = lab_on(store, true);
    lab.service.start().unwrap();
    let ada = Identity::user("ada");
    for id in &ids[1..] {
        assert_eq!(wait_until_ended(&lab.service, &ada, id), JobState::Completed, "{id}");
        assert_eq!(observable(&lab.service.result(&ada, id).unwrap()), observable(&on_cpu(&job)));
    }
    assert_eq!(lab.service.status(&ada, &ids[0]).unwrap().reason, Some(s2_proto::service::Reason::CrashedService));
    assert_eq!(lab.board.chip_runs(), 3, "each job that ran through a crash runs alone");
    lab.service.stop();
    let _ = std::fs::remove_file(&path);
}

#[test]
fn a_board_job_whose_pe_takes_over_half_the_tick_is_accepted_with_a_warning() {
    // Paced at 4 µs: a PE of the sequence generator takes about 3 µs of its own.
    let lab = lab_paced(Store::open(std::path::Path::new(":memory:")).unwrap(), false, Some(Duration::from_micros(4)));
    let ada = Identity::user("ada");
    let status = lab.service.submit(&ada, &Submission::new(Target::Board, seqgen(16, 50))).unwrap();
    assert_eq!(status.warnings.len(), 1, "{:?}", status.warnings);
    let warning = &status.warnings[0];
    assert_eq!(warning.code, s2_proto::service::WarningCode::TickOverrun);
    assert!(warning.message.contains("of each 4 µs tick"), "{}", warning.message);
    // The same job for the CPU twin, and at the default pace, is accepted without one.
    assert!(lab.service.submit(&ada, &Submission::new(Target::Sim, seqgen(16, 50))).unwrap().warnings.is_empty());
    let free = lab_on(Store::open(std::path::Path::new(":memory:")).unwrap(), false);
    assert!(free.service.submit(&ada, &Submission::new(Target::Board, seqgen(16, 50))).unwrap().warnings.is_empty());
}
