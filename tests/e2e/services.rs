//! The services as processes: `s2-gateway` (emulated board in-process) and `s2-sim`, driven over
//! HTTP by `s2` and by raw requests.

use s2_client::JobService;
use s2_e2e::{binary, root, run, scratch, start_service, Endpoint};
use s2_engine::seqgen::{design, SeqGenParams};
use s2_proto::service::{ApiError, JobState, JobStatus, Reason, Submission, Target};
use s2_proto::{codec, Job, RunResult};
use std::process::Command;
use std::time::{Duration, Instant};

/// `s2` with the service's token in `S2_TOKEN`.
fn s2(service: &Endpoint) -> Command {
    let mut command = Command::new(binary("s2"));
    command.current_dir(root()).env("S2_TOKEN", &service.token);
    command
}

fn post(api: &Endpoint, submission: &Submission) -> Result<JobStatus, (u16, ApiError)> {
    match api.request("POST", "/v1/jobs").send_string(&codec::to_json(submission)) {
        Ok(r) => Ok(codec::from_json(&r.into_string().unwrap()).unwrap()),
        Err(ureq::Error::Status(code, r)) => Err((code, codec::from_json(&r.into_string().unwrap()).unwrap())),
        Err(e) => panic!("{e}"),
    }
}

fn get<T: serde::de::DeserializeOwned>(api: &Endpoint, path: &str) -> T {
    let mut text = String::new();
    std::io::Read::read_to_string(&mut api.request("GET", path).call().unwrap().into_reader(), &mut text).unwrap();
    codec::from_json(&text).unwrap()
}

fn wait_for(api: &Endpoint, id: &str, done: impl Fn(&JobStatus) -> bool) -> JobStatus {
    let started = Instant::now();
    loop {
        let status: JobStatus = get(api, &format!("/v1/jobs/{id}"));
        if done(&status) {
            return status;
        }
        assert!(started.elapsed() < Duration::from_secs(60), "job {id} stuck in {:?}", status.state);
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn seqgen(nodes: u32, steps: u32) -> Job {
    design(&SeqGenParams::sized(nodes, steps)).unwrap().job
}

fn with_voltages(mut job: Job) -> Job {
    job.network.populations[0].record.voltages = s2_proto::VoltageRecord::All;
    job
}

fn observable(result: &RunResult) -> impl PartialEq + std::fmt::Debug {
    let voltages: Vec<_> = result.voltages.iter().map(s2_proto::VoltageTrace::bits).collect();
    (result.batches.clone(), voltages)
}

#[test]
fn board_and_sim_services_agree_bit_for_bit_and_stream_with_resume() {
    let dir = scratch("services_agree");
    let (_gateway, gateway) = start_service("s2-gateway", &dir.join("gw"), &[]);
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &[]);
    let job = with_voltages(seqgen(32, 1500));
    let on_board =
        post(&gateway, &Submission { owner: "ana".into(), ..Submission::new(Target::Board, job.clone()) }).unwrap();
    let on_sim = post(&sim, &Submission { owner: "ana".into(), ..Submission::new(Target::Sim, job) }).unwrap();
    let board_status = wait_for(&gateway, &on_board.id, |s| s.state.is_terminal());
    assert_eq!(board_status.state, JobState::Completed, "{board_status:?}");
    let phases: Vec<JobState> = board_status.history.iter().map(|t| t.state).collect();
    assert_eq!(
        phases,
        [
            JobState::Submitted,
            JobState::Queued,
            JobState::Mapping,
            JobState::Loading,
            JobState::Running,
            JobState::Reading,
            JobState::Completed
        ]
    );
    wait_for(&sim, &on_sim.id, |s| s.state == JobState::Completed);
    let a: RunResult = get(&gateway, &format!("/v1/jobs/{}/result", on_board.id));
    let b: RunResult = get(&sim, &format!("/v1/jobs/{}/result", on_sim.id));
    assert_eq!(observable(&a), observable(&b));

    // The stream replays stored batches; `--from-seq` resumes part way.
    let out = run(s2(&gateway).args(["spikes", &on_board.id, "--url", &gateway.url]));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(String::from_utf8_lossy(&out.stdout).lines().count(), a.batches.len());
    let out = run(s2(&gateway).args(["spikes", &on_board.id, "--from-seq", "10", "--url", &gateway.url]));
    let first: s2_proto::StreamRecord =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).lines().next().unwrap()).unwrap();
    assert!(matches!(first, s2_proto::StreamRecord::Batch(b) if b.seq == 10));
    let listed: Vec<JobStatus> = get(&gateway, "/v1/jobs?owner=ana&state=completed");
    assert_eq!(listed.len(), 1);
    let board: serde_json::Value = get(&gateway, "/v1/board");
    assert_eq!(board["runners"][0]["status"]["state"], "idle", "{board}");
    assert_eq!(board["runners"][0]["status"]["pes_in_use"], 0);
    assert_eq!(board["runners"][0]["status"]["chips"], 1);
    assert_eq!(board["runners"][0]["status"]["user_pes"], 148);
    assert_eq!(board["chip"]["user_pes"], 148);
}

#[test]
fn submit_follow_through_the_cli() {
    let dir = scratch("services_cli");
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &[]);
    let out_file = dir.join("result.json");
    let out = run(s2(&sim)
        .args(["submit", "examples/wta5.json", "--target", "sim", "--follow", "--url", &sim.url, "--out"])
        .arg(&out_file));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let result: RunResult = codec::from_json(&std::fs::read_to_string(&out_file).unwrap()).unwrap();
    assert_eq!(result.spikes().filter(|s| s.population == 0).count(), 21);
}

#[test]
fn bad_specs_wrong_targets_and_unknown_ids_are_json_errors() {
    let dir = scratch("services_errors");
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &[]);
    let mut job = seqgen(5, 10);
    if let s2_proto::Connector::OneToOne(w) = &mut job.network.projections[0].connector {
        w.weight = 300;
    }
    let (code, error) = post(&sim, &Submission::new(Target::Sim, job.clone())).unwrap_err();
    assert_eq!((code, error.code.as_str()), (400, "invalid_job"));
    assert_eq!(error.field.as_deref(), Some("job.network.projections[0].connector.one_to_one.weight"));
    let (code, error) = post(&sim, &Submission::new(Target::Board, seqgen(5, 10))).unwrap_err();
    assert_eq!((code, error.code.as_str()), (400, "wrong_target"));
    match sim.request("GET", "/v1/jobs/nope").call() {
        Err(ureq::Error::Status(404, _)) => {}
        other => panic!("expected 404, got {other:?}"),
    }
    match sim.request("POST", "/v1/jobs").send_string("{not json") {
        Err(ureq::Error::Status(400, _)) => {}
        other => panic!("expected 400, got {other:?}"),
    }
}

#[test]
fn cancel_queued_and_running_jobs() {
    let dir = scratch("services_cancel");
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &["--workers", "1"]);
    let long = seqgen(512, 3_000_000);
    let running = post(&sim, &Submission::new(Target::Sim, long.clone())).unwrap();
    let queued = post(&sim, &Submission::new(Target::Sim, long)).unwrap();
    wait_for(&sim, &running.id, |s| s.state == JobState::Running);
    let out = run(s2(&sim).args(["cancel", &queued.id, "--url", &sim.url]));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let status = wait_for(&sim, &queued.id, |s| s.state.is_terminal());
    assert_eq!((status.state, status.reason.map(Reason::as_str)), (JobState::Cancelled, Some("cancelled")));
    sim.request("DELETE", &format!("/v1/jobs/{}", running.id)).call().unwrap();
    let status = wait_for(&sim, &running.id, |s| s.state.is_terminal());
    assert_eq!(status.state, JobState::Cancelled);
    match sim.request("DELETE", &format!("/v1/jobs/{}", running.id)).call() {
        Err(ureq::Error::Status(409, _)) => {}
        other => panic!("cancelling an ended job: expected 409, got {other:?}"),
    }
}

#[test]
fn a_gateway_killed_mid_run_finishes_the_job_after_restart_with_identical_results() {
    gateway_killed_mid_run(&scratch("services_crash"), &[]);
}

#[test]
fn a_gateway_on_a_postgres_store_killed_mid_run_finishes_the_job_after_restart() {
    let postgres = s2_e2e::postgres::TestPostgres::start();
    gateway_killed_mid_run(&scratch("services_crash_postgres"), &["--store", &postgres.new_database()]);
}

fn gateway_killed_mid_run(dir: &std::path::Path, store: &[&str]) {
    let data = dir.join("gw");
    let job = seqgen(256, 20_000);
    let (gateway_process, gateway) = start_service("s2-gateway", &data, store);
    let submitted = post(&gateway, &Submission::new(Target::Board, job.clone())).unwrap();
    wait_for(&gateway, &submitted.id, |s| matches!(s.state, JobState::Running | JobState::Reading));
    // SIGKILL: no chance to clean up.
    let mut gateway_process = gateway_process;
    gateway_process.0.kill().unwrap();
    gateway_process.0.wait().unwrap();
    let (_restarted, gateway) = start_service("s2-gateway", &data, store);
    let status = wait_for(&gateway, &submitted.id, |s| s.state.is_terminal());
    assert_eq!(status.state, JobState::Completed, "{status:?}");
    assert_eq!(status.attempts, 2, "the interrupted attempt and the rerun");
    let result: RunResult = get(&gateway, &format!("/v1/jobs/{}/result", submitted.id));
    let reference = s2_engine::run(
        &mut s2_engine::FastEngine::new(&s2_proto::validate(&job, &s2_proto::Limits::default()).unwrap()),
        &job,
    );
    assert_eq!(observable(&result), observable(&reference));
}

#[test]
fn demo_runs_the_stack_and_reports_agreement() {
    let dir = scratch("demo");
    let out = run(Command::new(binary("s2")).args(["demo", "--nodes", "16", "--steps", "1500", "--out-dir"]).arg(&dir));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("board and sim agree bit for bit"), "{stdout}");
    assert!(stdout.contains("board phases:"), "{stdout}");
    assert!(dir.join("polar.svg").exists() && dir.join("raster.svg").exists());
}

#[test]
fn a_board_that_loses_every_datagram_fails_the_job_after_retries_with_the_reason() {
    let dir = scratch("services_board_fault");
    let (_board, board) = s2_e2e::start_board_emulator(&["--drop", "1.0"]);
    let (_gateway, gateway) = start_service("s2-gateway", &dir.join("gw"), &["--board", &board]);
    let submitted = post(&gateway, &Submission::new(Target::Board, seqgen(5, 50))).unwrap();
    let status = wait_for(&gateway, &submitted.id, |s| s.state.is_terminal());
    assert_eq!(
        (status.state, status.reason.map(Reason::as_str)),
        (JobState::Failed, Some("board_fault")),
        "{status:?}"
    );
    assert_eq!(status.attempts, 3);
    let message = status.message.unwrap();
    assert!(message.contains("no answer") && message.contains("after 3 attempt"), "{message}");
    // A job the chip cannot hold fails at once, without retries.
    let huge = seqgen(4000, 5000);
    let (_gateway2, gateway2) = start_service("s2-gateway", &dir.join("gw2"), &["--stored-stimulus"]);
    let submitted = post(&gateway2, &Submission::new(Target::Board, huge)).unwrap();
    let status = wait_for(&gateway2, &submitted.id, |s| s.state.is_terminal());
    assert_eq!(
        (status.state, status.reason.map(Reason::as_str), status.attempts),
        (JobState::Failed, Some("does_not_fit"), 1)
    );
}

#[test]
fn submit_and_follow_over_zenoh_match_http() {
    let dir = scratch("services_zenoh");
    let (gw_port, sim_port) = (s2_e2e::free_port(), s2_e2e::free_port());
    let gw_endpoint = format!("tcp/127.0.0.1:{gw_port}");
    let sim_endpoint = format!("tcp/127.0.0.1:{sim_port}");
    let (_gateway, gateway) = start_service("s2-gateway", &dir.join("gw"), &["--zenoh-listen", &gw_endpoint]);
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &["--zenoh-listen", &sim_endpoint]);
    let job = seqgen(16, 1200);

    let board =
        s2_client::ZenohClient::connect(std::slice::from_ref(&gw_endpoint), "s2/gateway", &gateway.token).unwrap();
    let submitted =
        board.submit(&Submission { owner: "zoe".into(), ..Submission::new(Target::Board, job.clone()) }).unwrap();
    let mut streamed = Vec::new();
    board.follow(&submitted.id, 0, &mut |batch| streamed.push(batch)).unwrap();
    assert_eq!(board.status(&submitted.id).unwrap().state, JobState::Completed);
    assert_eq!(streamed.iter().map(|b| b.seq).collect::<Vec<_>>(), (0..streamed.len() as u64).collect::<Vec<_>>());

    let cpu = s2_client::ZenohClient::connect(&[sim_endpoint], "s2/sim", &sim.token).unwrap();
    let on_sim = cpu.submit(&Submission { owner: "zoe".into(), ..Submission::new(Target::Sim, job.clone()) }).unwrap();
    let mut from_sim = Vec::new();
    cpu.follow(&on_sim.id, 0, &mut |batch| from_sim.push(batch)).unwrap();
    assert_eq!(streamed, from_sim, "board and sim spike streams over zenoh are identical");

    // The same job over HTTP gives the same batches.
    let over_http: RunResult = get(&gateway, &format!("/v1/jobs/{}/result", submitted.id));
    assert_eq!(over_http.batches, streamed);
    assert!(board.list().unwrap().iter().any(|s| s.id == submitted.id));
    let error = board.submit(&Submission::new(Target::Sim, Job { format: 2, ..job }));
    assert!(matches!(error, Err(s2_client::ClientError::Api(e)) if e.code == "invalid_job"));
    let _ = sim;

    // The command line over zenoh.
    let out = run(s2(&gateway).args([
        "submit",
        "examples/wta5.json",
        "--target",
        "board",
        "--via",
        "zenoh",
        "--zenoh",
        &gw_endpoint,
        "--follow",
    ]));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn every_documented_route_is_served_and_sse_and_size_limits_work() {
    let dir = scratch("services_routes");
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &[]);
    let job = post(&sim, &Submission::new(Target::Sim, seqgen(5, 300))).unwrap();
    wait_for(&sim, &job.id, |s| s.state == JobState::Completed);
    let doc: serde_json::Value = get(&sim, "/v1/openapi.json");
    let paths = doc["paths"].as_object().unwrap();
    assert!(paths.len() >= 8);
    for (path, methods) in paths {
        for method in methods.as_object().unwrap().keys() {
            let request = sim.request(&method.to_uppercase(), &path.replace("{id}", &job.id));
            let answer = if method == "post" { request.send_string("{}") } else { request.call() };
            // Any answer but an unknown route: handled errors carry a JSON body.
            match answer {
                Ok(_) => {}
                Err(ureq::Error::Status(code, response)) => {
                    let body = response.into_string().unwrap();
                    assert!(code != 405 && body.contains("\"code\""), "{method} {path}: {code} {body}");
                }
                Err(e) => panic!("{method} {path}: {e}"),
            }
        }
    }
    // Server-sent events on request.
    let response =
        sim.request("GET", &format!("/v1/jobs/{}/spikes", job.id)).set("accept", "text/event-stream").call().unwrap();
    assert_eq!(response.content_type(), "text/event-stream");
    let text = response.into_string().unwrap();
    assert!(text.starts_with("event: batch\ndata: {\"type\":\"batch\",\"seq\":0"), "{}", &text[..80.min(text.len())]);
    assert_eq!(text.matches("event: batch").count(), 3);
    // Oversized bodies are refused with a JSON error.
    let huge = "x".repeat(17 << 20);
    match sim.request("POST", "/v1/jobs").send_string(&huge) {
        Err(ureq::Error::Status(413, r)) => assert!(r.into_string().unwrap().contains("too_large")),
        other => panic!("expected 413, got {:?}", other.map(|r| r.status())),
    }
}

#[test]
fn quotas_from_the_config_file_refuse_with_429_naming_the_quota() {
    let dir = scratch("services_quota");
    let config = dir.join("sim.toml");
    std::fs::write(&config, "max_steps_per_job = 1000\nmax_queued_per_user = 50\n").unwrap();
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &["--config", config.to_str().unwrap()]);
    let (code, error) =
        post(&sim, &Submission { owner: "ada".into(), ..Submission::new(Target::Sim, seqgen(5, 5000)) }).unwrap_err();
    assert_eq!((code, error.code.as_str(), error.field.as_deref()), (429, "quota_exceeded", Some("max_steps_per_job")));
    assert!(error.message.contains("5000 steps"), "{}", error.message);
    post(&sim, &Submission { owner: "ada".into(), ..Submission::new(Target::Sim, seqgen(5, 500)) }).unwrap();
}

#[test]
fn queued_jobs_show_their_place_and_an_eta() {
    let dir = scratch("services_queue_place");
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &["--workers", "1"]);
    let quick = post(&sim, &Submission::new(Target::Sim, seqgen(64, 20_000))).unwrap();
    wait_for(&sim, &quick.id, |s| s.state == JobState::Completed);
    let long = seqgen(512, 3_000_000);
    let running = post(&sim, &Submission::new(Target::Sim, long.clone())).unwrap();
    wait_for(&sim, &running.id, |s| s.state == JobState::Running);
    let queued: Vec<JobStatus> =
        (0..3).map(|_| post(&sim, &Submission::new(Target::Sim, long.clone())).unwrap()).collect();
    let places: Vec<(Option<u32>, Option<u64>)> = queued
        .iter()
        .map(|q| {
            let s: JobStatus = get(&sim, &format!("/v1/jobs/{}", q.id));
            (s.queue_position, s.eta_ms)
        })
        .collect();
    assert_eq!(places.iter().map(|p| p.0).collect::<Vec<_>>(), [Some(1), Some(2), Some(3)]);
    let etas: Vec<u64> = places.iter().map(|p| p.1.expect("an ETA once a job has completed")).collect();
    assert!(etas[0] <= etas[1] && etas[1] <= etas[2], "{etas:?}");
    let running_status: JobStatus = get(&sim, &format!("/v1/jobs/{}", running.id));
    assert_eq!(running_status.queue_position, None);
    for job in queued.iter().chain([&running]) {
        sim.request("DELETE", &format!("/v1/jobs/{}", job.id)).call().unwrap();
    }
}
