//! A lab of several services on one PostgreSQL store: two gateways with their own emulated
//! boards and two simulation services, each its own process. Jobs submitted to any service run
//! on any suitable one; a service killed with SIGKILL has its running job retried by another;
//! every result is the twin's, bit for bit.

use s2_e2e::postgres::TestPostgres;
use s2_e2e::{scratch, start_service, Endpoint, Running};
use s2_engine::seqgen::{design, SeqGenParams};
use s2_proto::service::{JobState, JobStatus, LabView, MemberState, Submission, Target};
use s2_proto::{codec, Job, RunResult};
use std::collections::{BTreeMap, BTreeSet};
use std::time::{Duration, Instant};

fn get<T: serde::de::DeserializeOwned>(api: &Endpoint, path: &str) -> T {
    let text = api.request("GET", path).call().unwrap().into_string().unwrap();
    codec::from_json(&text).unwrap_or_else(|e| panic!("{path}: {e}: {text}"))
}

fn submit(api: &Endpoint, submission: &Submission) -> JobStatus {
    let answer = api.request("POST", "/v1/jobs").send_string(&codec::to_json(submission));
    match answer {
        Ok(r) => codec::from_json(&r.into_string().unwrap()).unwrap(),
        Err(ureq::Error::Status(code, r)) => panic!("{code}: {}", r.into_string().unwrap()),
        Err(e) => panic!("{e}"),
    }
}

/// Poll a job through `api` until `done` holds (at most `limit`).
fn wait_for(api: &Endpoint, id: &str, limit: Duration, done: impl Fn(&JobStatus) -> bool) -> JobStatus {
    let started = Instant::now();
    loop {
        let status: JobStatus = get(api, &format!("/v1/jobs/{id}"));
        if done(&status) {
            return status;
        }
        assert!(started.elapsed() < limit, "job {id} stuck in {:?} (ran by {:?})", status.state, status.ran_by);
        std::thread::sleep(Duration::from_millis(25));
    }
}

fn twin(job: &Job) -> RunResult {
    s2_engine::run(
        &mut s2_engine::FastEngine::new(&s2_proto::validate(job, &s2_proto::Limits::default()).unwrap()),
        job,
    )
}

fn same_spikes(result: &RunResult, reference: &RunResult) -> bool {
    result.batches == reference.batches
        && result
            .voltages
            .iter()
            .map(s2_proto::VoltageTrace::bits)
            .eq(reference.voltages.iter().map(s2_proto::VoltageTrace::bits))
}

/// 512 neurons driven below threshold for `steps` steps: never at rest, never spiking, so the
/// CPU twin takes a few seconds over a million steps and the result stays small.
fn quiet(steps: u32) -> Job {
    let text = format!(
        r#"{{"format": 1, "name": "quiet", "network": {{"populations": [
            {{"name": "p", "size": 4096, "model": "lif", "params": {{"beta": 0.9, "bias": 0.01}}, "record": {{"spikes": true}}}}
        ], "projections": []}}, "stimulus": [], "run": {{"steps": {steps}}}}}"#
    );
    codec::job_from_json(&text).unwrap()
}

/// The lab: its store's server and its services by name.
struct Lab {
    _postgres: TestPostgres,
    url: String,
    dir: std::path::PathBuf,
    services: BTreeMap<&'static str, (Running, Endpoint)>,
}

impl Lab {
    fn start(dir: std::path::PathBuf) -> Lab {
        let postgres = TestPostgres::start();
        let url = postgres.new_database();
        let mut lab = Lab { _postgres: postgres, url, dir, services: BTreeMap::new() };
        for name in ["board-a", "board-b", "sim-c", "sim-d"] {
            lab.start_member(name);
        }
        lab
    }

    fn start_member(&mut self, name: &'static str) {
        let program = if name.starts_with("board") { "s2-gateway" } else { "s2-sim" };
        let service = start_service(program, &self.dir.join(name), &["--store", &self.url, "--name", name]);
        self.services.insert(name, service);
    }

    fn api(&self, name: &str) -> &Endpoint {
        &self.services[name].1
    }

    /// SIGKILL: no chance to clean up.
    fn kill(&mut self, name: &str) {
        let (mut process, _) = self.services.remove(name).unwrap();
        process.0.kill().unwrap();
        process.0.wait().unwrap();
    }
}

/// Submit `job` for `target` through service `via`, SIGKILL the service that runs it once it
/// runs, and wait for the job to complete elsewhere, as its second attempt: the killed service's
/// name and the job's last status.
fn kill_its_runner(lab: &mut Lab, via: &'static str, target: Target, job: &Job) -> (String, JobStatus) {
    let status = submit(lab.api(via), &Submission::new(target, job.clone()));
    let running = wait_for(lab.api(via), &status.id, Duration::from_secs(60), |s| s.state == JobState::Running);
    let victim = running.ran_by.clone().unwrap();
    lab.kill(&victim);
    let done = wait_for(lab.api(via), &status.id, Duration::from_secs(90), |s| s.state.is_terminal());
    assert_eq!((done.state, done.attempts), (JobState::Completed, 2), "{done:?}");
    (victim, done)
}

#[test]
fn a_lab_of_two_boards_and_two_sim_services_shares_its_jobs_and_survives_kill_9() {
    let mut lab = Lab::start(scratch("lab"));
    // Every member sees the whole lab.
    let view: LabView = get(lab.api("sim-d"), "/v1/lab");
    let members: Vec<_> = view.members.iter().map(|m| (m.name.as_str(), m.service.as_str())).collect();
    assert_eq!(
        members,
        [("board-a", "s2-gateway"), ("board-b", "s2-gateway"), ("sim-c", "s2-sim"), ("sim-d", "s2-sim")]
    );
    assert!(view.members.iter().all(|m| m.state == MemberState::Idle && m.seen_ms_ago < 2000), "{view:?}");
    assert!(view.members[0].board.as_deref().unwrap().starts_with("SpiNNaker2 board at 127.0.0.1:"));

    // So does `s2 lab`.
    let out = s2_e2e::run(
        std::process::Command::new(s2_e2e::binary("s2"))
            .args(["lab", "--url", &lab.api("board-a").url])
            .env("S2_TOKEN", &lab.api("board-a").token),
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for name in ["board-a", "board-b", "sim-c", "sim-d"] {
        assert!(text.lines().any(|l| l.starts_with(name) && l.contains("idle")), "{name} in {text}");
    }
    // And each service's metrics, for a scraper that reaches only one of them.
    let metrics = lab.api("sim-d").request("GET", "/metrics").call().unwrap().into_string().unwrap();
    for name in ["board-a", "board-b", "sim-c", "sim-d"] {
        let series = format!("s2_lab_member_running_jobs{{service=\"s2-sim\",member=\"{name}\",state=\"idle\"}} 0");
        assert!(metrics.contains(&series), "{series} in {metrics}");
    }

    // Board jobs handed to a simulation service, which has no board, run on the lab's boards.
    let jobs: Vec<Job> = (0..24).map(|k| design(&SeqGenParams::sized(16, 300 + 10 * k)).unwrap().job).collect();
    let submitted: Vec<JobStatus> =
        jobs.iter().map(|job| submit(lab.api("sim-c"), &Submission::new(Target::Board, job.clone()))).collect();
    let mut boards = BTreeSet::new();
    for (status, job) in submitted.iter().zip(&jobs) {
        let done = wait_for(lab.api("board-b"), &status.id, Duration::from_secs(120), |s| s.state.is_terminal());
        assert_eq!((done.state, done.runs_on), (JobState::Completed, Some(Target::Board)), "{done:?}");
        boards.insert(done.ran_by.clone().unwrap());
        // Its result through any service.
        let result: RunResult = get(lab.api("sim-d"), &format!("/v1/jobs/{}/result", status.id));
        assert!(same_spikes(&result, &twin(job)), "job {} differs from the twin", status.id);
    }
    assert_eq!(boards, ["board-a", "board-b"].map(String::from).into_iter().collect(), "both boards took jobs");

    // A job may name its board; a board the lab lacks is refused, naming the target.
    // While board-b is paused, the job waits in its queue, with its place there.
    lab.api("board-b").request("POST", "/v1/admin/pause").call().unwrap();
    let named = submit(lab.api("sim-d"), &Submission::new("board:board-b".parse().unwrap(), jobs[0].clone()));
    let waiting: JobStatus = get(lab.api("board-b"), &format!("/v1/jobs/{}", named.id));
    assert_eq!((waiting.state, waiting.queue_position), (JobState::Queued, Some(1)), "{waiting:?}");
    lab.api("board-b").request("POST", "/v1/admin/resume").call().unwrap();
    let done = wait_for(lab.api("sim-d"), &named.id, Duration::from_secs(60), |s| s.state.is_terminal());
    assert_eq!((done.state, done.ran_by.as_deref()), (JobState::Completed, Some("board-b")), "{done:?}");
    assert_eq!(done.target.to_string(), "board:board-b");
    let refused = lab
        .api("sim-d")
        .request("POST", "/v1/jobs")
        .send_string(&codec::to_json(&Submission::new("board:board-z".parse().unwrap(), jobs[0].clone())));
    match refused {
        Err(ureq::Error::Status(400, r)) => {
            let error: s2_proto::service::ApiError = codec::from_json(&r.into_string().unwrap()).unwrap();
            assert_eq!((error.code.as_str(), error.field.as_deref()), ("wrong_target", Some("target")), "{error:?}");
        }
        other => panic!("a board the lab lacks: {other:?}"),
    }

    // A job running on one board cancelled through another service.
    let long = design(&SeqGenParams::sized(256, 400_000)).unwrap().job;
    let status = submit(lab.api("sim-c"), &Submission::new(Target::Board, long));
    wait_for(lab.api("sim-c"), &status.id, Duration::from_secs(60), |s| s.state == JobState::Running);
    lab.api("sim-d").request("DELETE", &format!("/v1/jobs/{}", status.id)).call().unwrap();
    let done = wait_for(lab.api("sim-d"), &status.id, Duration::from_secs(30), |s| s.state.is_terminal());
    assert_eq!(done.state, JobState::Cancelled, "{done:?}");

    // A gateway killed mid-run: the other board retries its job; its name is free again after.
    let long = design(&SeqGenParams::sized(256, 20_000)).unwrap().job;
    let (victim, done) = kill_its_runner(&mut lab, "sim-c", Target::Board, &long);
    let survivor = done.ran_by.clone().unwrap();
    assert!(survivor.starts_with("board") && survivor != victim, "{victim} → {survivor}");
    let result: RunResult = get(lab.api(&survivor), &format!("/v1/jobs/{}/result", done.id));
    assert!(same_spikes(&result, &twin(&long)));
    let view: LabView = get(lab.api("sim-c"), "/v1/lab");
    assert_eq!(view.members.iter().find(|m| m.name == victim).unwrap().state, MemberState::Silent);
    let victim: &'static str = if victim == "board-a" { "board-a" } else { "board-b" };
    lab.start_member(victim);
    let view: LabView = get(lab.api(victim), "/v1/lab");
    assert_eq!(view.members.iter().find(|m| m.name == victim).unwrap().state, MemberState::Idle);

    // A simulation service killed mid-run: the other one runs the job again. (The gateways'
    // CPU twins are paused, so that a simulation service takes the job.)
    for gateway in ["board-a", "board-b"] {
        lab.api(gateway).request("POST", "/v1/admin/pause").call().unwrap();
    }
    let quiet = quiet(1_000_000);
    let (victim, done) = kill_its_runner(&mut lab, "board-a", Target::Sim, &quiet);
    let survivor = done.ran_by.clone().unwrap();
    assert!(victim.starts_with("sim") && survivor.starts_with("sim") && survivor != victim, "{victim} → {survivor}");
    let result: RunResult = get(lab.api("board-b"), &format!("/v1/jobs/{}/result", done.id));
    assert_eq!(result.batches, twin(&quiet).batches);
}
