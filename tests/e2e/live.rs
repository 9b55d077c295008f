//! Live jobs over zenoh against the real services: the example robot end to end, leases, the
//! queue behind a live job, counters, sequence gaps and late inputs.

use s2_client::{JobService, ZenohClient};
use s2_e2e::{binary, run, scratch, start_service, wait_for};
use s2_proto::live::{Inject, Live, LiveInput};
use s2_proto::service::{JobState, Reason, Submission, Target};
use s2_proto::{codec, Job};
use std::process::Command;
use std::time::{Duration, Instant};

fn wta5(steps: u32) -> Job {
    let mut job: Job = codec::job_from_json(include_str!("../../examples/wta5.json")).unwrap();
    job.run.steps = steps;
    job.run.batch_steps = 1;
    job
}

#[test]
fn the_example_robot_steers_the_sequence_generator_and_its_arm_follows() {
    let dir = scratch("live_robot");
    let endpoint = format!("tcp/127.0.0.1:{}", s2_e2e::free_port());
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &["--zenoh-listen", &endpoint]);
    let out = run(Command::new(binary("s2-arm"))
        .args(["--zenoh", &endpoint, "--prefix", "s2/sim", "--ticks", "3000", "--csv"])
        .arg(dir.join("arm.csv"))
        .env("S2_TOKEN", &sim.token));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("reverse (at 30 % of the run)") && stdout.contains("faster"), "{stdout}");
    // Both directions happened: the live message reversed the rotation.
    let handovers = stdout.lines().find(|l| l.starts_with("done:")).unwrap();
    let count = |word: &str| -> u32 {
        handovers.split(", ").find_map(|part| part.strip_prefix("handovers ")).map_or(0, |part| {
            let (up, down) = part.split_once(" / ").unwrap();
            if word == "ascending" {
                up.trim_end_matches(" ascending").parse().unwrap()
            } else {
                down.split(' ').next().unwrap().parse().unwrap()
            }
        })
    };
    assert!(count("ascending") >= 5 && count("descending") >= 5, "{handovers}");
    assert!(stdout.contains("3 inputs applied") || stdout.contains("5 inputs applied"), "{stdout}");
    let csv = std::fs::read_to_string(dir.join("arm.csv")).unwrap();
    assert!(csv.lines().count() > 2500, "a control step per tick");
}

#[test]
fn the_client_examples_submit_and_follow_a_job_and_hold_a_live_one() {
    let dir = scratch("client_examples");
    let endpoint = format!("tcp/127.0.0.1:{}", s2_e2e::free_port());
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &["--zenoh-listen", &endpoint]);
    let example = |name: &str| {
        let mut command = Command::new(binary(&format!("examples/{name}")));
        command.current_dir(s2_e2e::root()).env("S2_TOKEN", &sim.token);
        command
    };
    let output = run(example("submit").args([sim.url.as_str(), "examples/wta5.json", "sim"]));
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{stdout}{}", String::from_utf8_lossy(&output.stderr));
    let expected = run_summary(&wta5_example());
    assert!(stdout.contains("completed on ") && stdout.contains(&format!(": {expected}")), "{stdout}");
    let output = run(example("live").args([endpoint.as_str(), "s2/sim", "examples/wta5.json", "kick"]));
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{stdout}{}", String::from_utf8_lossy(&output.stderr));
    assert!(stdout.contains("steps live:") && stdout.contains("inputs injected"), "{stdout}");
}

fn wta5_example() -> Job {
    codec::job_from_json(include_str!("../../examples/wta5.json")).unwrap()
}

/// "N steps, M spikes (R of them recorded and streamed)" of `job` run on the CPU, as the submit
/// example prints it.
fn run_summary(job: &Job) -> String {
    let valid = s2_proto::validate(job, &s2_proto::Limits::default()).unwrap();
    let result = s2_engine::run(&mut s2_engine::FastEngine::new(&valid), job);
    let recorded: usize = result.batches.iter().map(|b| b.spikes.len()).sum();
    let summary = &result.summary;
    format!("{} steps, {} spikes ({recorded} of them recorded and streamed)", summary.steps, summary.total_spikes)
}

#[test]
fn a_lost_lease_ends_the_live_job_and_the_queued_job_starts() {
    let dir = scratch("live_lease");
    let endpoint = format!("tcp/127.0.0.1:{}", s2_e2e::free_port());
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &["--zenoh-listen", &endpoint, "--workers", "1"]);
    let client = ZenohClient::connect(std::slice::from_ref(&endpoint), "s2/sim", &sim.token).unwrap();
    let live = Live { tick_us: Some(1000), lease_ms: 300, seqgen: None };
    let submission = Submission { live: Some(live), ..Submission::new(Target::Sim, wta5(1_000_000)) };
    let mut job = client.start_live(&submission).unwrap();
    // Some steps run, so that step 0 is past when its input arrives.
    wait_for(&client, &job.id, |s| s.live.as_ref().is_some_and(|c| c.step >= 2));
    let batch = Submission::new(Target::Sim, wta5(200));
    let queued = client.submit(&batch).unwrap();

    // Inputs: one for a step long past (dropped), then a gap of three sequence numbers.
    job.send(Some(0), LiveInput::Inject(Inject { population: "kick".into(), neurons: vec![0] })).unwrap();
    job.skip_seq(3);
    job.send(None, LiveInput::KeepAlive).unwrap();
    job.send(None, LiveInput::Inject(Inject { population: "kick".into(), neurons: vec![0] })).unwrap();
    let counters = wait_for(&client, &job.id, |s| s.live.as_ref().is_some_and(|c| c.inputs_applied >= 1)).live.unwrap();
    assert_eq!((counters.inputs_dropped, counters.input_gaps), (1, 3), "{counters:?}");
    assert!(job.next_batch(Duration::from_secs(2)).unwrap().is_some(), "live batches arrive");
    assert_eq!(client.status(&queued.id).unwrap().state, JobState::Queued, "batch jobs wait behind the live job");

    let id = job.id.clone();
    let dropped = Instant::now();
    drop(job);
    let ended = wait_for(&client, &id, |s| s.state.is_terminal());
    assert_eq!(
        (ended.state, ended.reason.map(Reason::as_str)),
        (JobState::Completed, Some("lease_expired")),
        "{ended:?}"
    );
    assert!(dropped.elapsed() < Duration::from_secs(5), "the lease ran out in {:?}", dropped.elapsed());
    assert!(ended.live.as_ref().unwrap().step > 0);
    assert_eq!(wait_for(&client, &queued.id, |s| s.state.is_terminal()).state, JobState::Completed);
    // The live job's batches are all stored.
    let stored = client.batches(&id, 0).unwrap();
    assert_eq!(stored.len() as u64, client.status(&id).unwrap().batches);
    assert!(stored.iter().enumerate().all(|(k, b)| b.seq == k as u64));
    assert_eq!(stored.last().unwrap().step_end, ended.live.as_ref().map_or(0, |c| c.step));
}

#[test]
fn board_and_sim_live_runs_given_the_same_timed_inputs_produce_identical_spikes() {
    use s2_engine::seqgen::{design, names, SeqGenParams};
    use s2_proto::live::{SeqGenControl, SeqGenDirection};
    let dir = scratch("live_board_sim");
    let (gw_port, sim_port) = (s2_e2e::free_port(), s2_e2e::free_port());
    let (gw_endpoint, sim_endpoint) = (format!("tcp/127.0.0.1:{gw_port}"), format!("tcp/127.0.0.1:{sim_port}"));
    let (_gateway, gateway) = start_service("s2-gateway", &dir.join("gw"), &["--zenoh-listen", &gw_endpoint]);
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &["--zenoh-listen", &sim_endpoint]);
    let params = SeqGenParams::sized(16, 2500);
    let mut job = design(&params).unwrap().job;
    job.run.batch_steps = 10;
    let live = Live { tick_us: Some(1000), lease_ms: 3000, seqgen: Some(params.design.clone()) };
    let run_on = |endpoint: &str, prefix: &str, token: &str, target: Target| {
        use zenoh::Wait;
        let client = ZenohClient::connect(&[endpoint.to_string()], prefix, token).unwrap();
        // A watcher of the job's events: each second of the run, its status with the counters.
        let config = s2_client::session_config(None, &[], &[endpoint.to_string()]).unwrap();
        let watcher = zenoh::open(config).wait().unwrap();
        let events = watcher.declare_subscriber(format!("{prefix}/owners/*/jobs/*/events")).wait().unwrap();
        let submission = Submission { live: Some(live.clone()), ..Submission::new(target, job.clone()) };
        let mut run = client.start_live(&submission).unwrap();
        assert!(run.next_batch(Duration::from_secs(20)).unwrap().is_some(), "{prefix}: the live job runs");
        // The same timed inputs, well ahead of their steps.
        let reverse = SeqGenControl { direction: Some(SeqGenDirection::Descending), ..SeqGenControl::default() };
        run.send(Some(1200), LiveInput::SeqGen(reverse)).unwrap();
        run.send(Some(1900), LiveInput::Inject(Inject { population: names::KICK.into(), neurons: vec![7] })).unwrap();
        let ended = wait_for(&client, &run.id, |s| s.state.is_terminal());
        assert_eq!(ended.state, JobState::Completed, "{prefix}: {ended:?}");
        let counters = ended.live.clone().unwrap();
        assert_eq!((counters.inputs_applied, counters.inputs_dropped), (3, 0), "{prefix}: {counters:?}");
        assert_eq!(counters.outputs_dropped, 0, "{prefix}: {counters:?}");
        let live_events = events
            .drain()
            .filter_map(|sample| {
                codec::from_postcard::<s2_proto::service::JobStatus>(&sample.payload().to_bytes()).ok()
            })
            .filter(|status| status.state == JobState::Running && status.live.as_ref().is_some_and(|c| c.step > 0))
            .count();
        assert!(live_events >= 1, "{prefix}: the running job's counters published each second");
        client.batches(&run.id, 0).unwrap()
    };
    let on_board = run_on(&gw_endpoint, "s2/gateway", &gateway.token, Target::Board);
    let on_sim = run_on(&sim_endpoint, "s2/sim", &sim.token, Target::Sim);
    assert_eq!((on_board.len(), on_sim.len()), (250, 250));
    if let Some(k) = (0..250).find(|&k| on_board[k] != on_sim[k]) {
        panic!("board and CPU twin differ from batch {k}:\nboard {:?}\nsim   {:?}", on_board[k], on_sim[k]);
    }
}

/// `s2 live` against a paused service: the input lines it sends while the job waits in the queue
/// are kept for the job's start, a line naming an unknown population is refused with its field
/// and not sent, and the spikes stream out as JSON lines.
#[test]
fn s2_live_sends_input_lines_kept_while_the_job_is_queued_and_streams_its_spikes() {
    let dir = scratch("live_cli");
    let endpoint = format!("tcp/127.0.0.1:{}", s2_e2e::free_port());
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &["--zenoh-listen", &endpoint]);
    let http = s2_client::HttpClient::new(&sim.url).with_token(&sim.token);
    // A spike source and a relay neuron that fires the step after each input spike.
    let relay = s2_e2e::root().join("examples/relay.json");
    let relay = relay.to_str().unwrap();
    let inputs = [
        r#"{"step": 100, "input": {"inject": {"population": "input", "neurons": [0]}}}"#,
        r#"{"input": {"inject": {"population": "input", "neurons": [0]}}}"#,
        r#"{"step": 5, "input": {"inject": {"population": "nope", "neurons": [0]}}}"#,
    ];
    std::fs::write(dir.join("inputs.ndjson"), inputs.join("\n")).unwrap();
    http.admin("pause").unwrap();
    let mut command = Command::new(binary("s2"));
    command
        .args(["live", relay, "--target", "sim", "--zenoh", &endpoint, "--url", &sim.url])
        .args(["--inputs", "inputs.ndjson", "--out", "result.json"])
        .current_dir(&dir)
        .env("S2_TOKEN", &sim.token);
    let live = std::thread::spawn(move || s2_e2e::run_with_input(&mut command, None, Duration::from_secs(60)));
    let queued = wait_for_job(&http);
    assert_eq!(queued.state, JobState::Queued);
    // Time for the inputs to arrive while the job waits.
    std::thread::sleep(Duration::from_secs(1));
    http.admin("resume").unwrap();
    let out = live.join().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(!out.status.success(), "a refused line fails the command: {stderr}");
    assert!(stderr.contains(r#"inputs line 3 not sent: input.population: no population is called "nope""#), "{stderr}");
    assert!(stderr.contains("2 inputs applied"), "{stderr}");
    let mut relay_steps = Vec::new();
    for line in stdout.lines() {
        if let Ok(s2_proto::StreamRecord::Batch(batch)) = serde_json::from_str(line) {
            relay_steps.extend(batch.spikes.iter().map(|s| s.step));
        }
    }
    // The input without a step landed on the first step, the other on its own; the relay fires
    // one step after each.
    assert_eq!(relay_steps, [1, 101], "{stdout}");
    let result: s2_proto::RunResult =
        serde_json::from_str(&std::fs::read_to_string(dir.join("result.json")).unwrap()).unwrap();
    assert_eq!(result.spikes().map(|s| s.step).collect::<Vec<_>>(), [1, 101]);

    // Free-running, the 400 steps take well under a millisecond: the job starts only once the
    // command is there, so every batch reaches it, from the first.
    let out = run(Command::new(binary("s2"))
        .args(["live", relay, "--target", "sim", "--tick-us", "0", "--zenoh", &endpoint])
        .current_dir(&dir)
        .env("S2_TOKEN", &sim.token));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let seqs: Vec<u64> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|line| match serde_json::from_str(line) {
            Ok(s2_proto::StreamRecord::Batch(batch)) => Some(batch.seq),
            _ => None,
        })
        .collect();
    assert_eq!(seqs, (0..20).collect::<Vec<u64>>());
}

/// A live job whose owner never shows up (no message) does not run: it ends
/// cancelled with reason `lease_expired` once the lease has passed, and the queue goes on.
#[test]
fn a_live_job_whose_owner_never_comes_ends_without_running() {
    let dir = scratch("live_unattended");
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &[]);
    let http = s2_client::HttpClient::new(&sim.url).with_token(&sim.token);
    let live = Live { tick_us: Some(1000), lease_ms: 300, seqgen: None };
    let submission = Submission { live: Some(live), ..Submission::new(Target::Sim, wta5(100_000)) };
    let started = Instant::now();
    let unattended = http.submit(&submission).unwrap();
    let batch = http.submit(&Submission { live: None, job: wta5(200), ..submission }).unwrap();
    let ended = wait_for(&http, &unattended.id, |s| s.state.is_terminal());
    assert_eq!(ended.state, JobState::Cancelled, "{ended:?}");
    assert_eq!(ended.reason.map(Reason::as_str), Some("lease_expired"));
    assert_eq!(ended.batches, 0, "it never ran");
    assert!(started.elapsed() >= Duration::from_millis(300), "it waited out the lease");
    assert_eq!(wait_for(&http, &batch.id, |s| s.state.is_terminal()).state, JobState::Completed);
}

/// The one job a service knows, once it knows one.
fn wait_for_job(client: &dyn JobService) -> s2_proto::service::JobStatus {
    let started = Instant::now();
    loop {
        if let Some(job) = client.list().unwrap().into_iter().next() {
            return job;
        }
        assert!(started.elapsed() < Duration::from_secs(30), "no job submitted");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A live job's lease is held by its owner's messages alone: a stranger's liveliness tokens on
/// any lease-like key and its keep-alives (with a token of its own, or none) neither start nor
/// hold the job; the owner's keep-alives do, and once they stop the job ends.
#[test]
fn only_the_owners_messages_hold_a_live_job() {
    use zenoh::Wait;
    let dir = scratch("live_lease_owner");
    let endpoint = format!("tcp/127.0.0.1:{}", s2_e2e::free_port());
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &["--zenoh-listen", &endpoint, "--workers", "1"]);
    let http = s2_client::HttpClient::new(&sim.url).with_token(&sim.token);
    let stranger =
        zenoh::open(s2_client::session_config(None, &[], std::slice::from_ref(&endpoint)).unwrap()).wait().unwrap();
    let live = Live { tick_us: Some(1000), lease_ms: 500, seqgen: None };
    let submission = Submission { live: Some(live), ..Submission::new(Target::Sim, wta5(100_000)) };
    let keep_alive = |seq: u64| format!(r#"{{"seq": {seq}, "input": "keep_alive"}}"#);

    let held_by_strangers = http.submit(&submission).unwrap();
    let id = &held_by_strangers.id;
    let _tokens: Vec<_> =
        [format!("s2/sim/jobs/{id}/lease"), format!("s2/sim/jobs/{id}/lease/0123"), format!("s2/sim/jobs/{id}")]
            .into_iter()
            .map(|key| stranger.liveliness().declare_token(key).wait().unwrap())
            .collect();
    let input = s2_proto::zenoh_api::input_key("s2/sim", id);
    for seq in 0..10 {
        stranger.put(&input, keep_alive(seq)).attachment("a-guessed-token").wait().unwrap();
        stranger.put(&input, keep_alive(seq)).wait().unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }
    let ended = wait_for(&http, id, |s| s.state.is_terminal());
    assert_eq!((ended.state, ended.reason), (JobState::Cancelled, Some(Reason::LeaseExpired)), "{ended:?}");
    assert_eq!(ended.batches, 0, "it never ran");

    let owned = http.submit(&submission).unwrap();
    let input = format!("/v1/jobs/{}/input", owned.id);
    let holding = Instant::now();
    for seq in 0.. {
        assert_eq!(sim.request("POST", &input).send_string(&keep_alive(seq)).unwrap().status(), 202);
        if holding.elapsed() > Duration::from_millis(2000) {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let running = http.status(&owned.id).unwrap();
    assert_eq!(running.state, JobState::Running, "the owner's keep-alives hold it past four leases: {running:?}");
    let stopped = Instant::now();
    let ended = wait_for(&http, &owned.id, |s| s.state.is_terminal());
    assert_eq!(ended.reason, Some(Reason::LeaseExpired), "{ended:?}");
    assert!(stopped.elapsed() < Duration::from_secs(3), "the lease ran out in {:?}", stopped.elapsed());
}

/// A client that speaks JSON alone (a Python or ROS 2 robot) over zenoh: its JSON queries are
/// answered in JSON, the live job it submitted publishes in JSON, its JSON inputs steer the job,
/// and a bad field is named in a JSON refusal; a postcard client of the same service still gets
/// postcard.
#[test]
fn a_json_speaking_client_submits_steers_and_hears_a_live_job_over_zenoh() {
    use zenoh::bytes::Encoding;
    use zenoh::Wait;
    let dir = scratch("live_json");
    let endpoint = format!("tcp/127.0.0.1:{}", s2_e2e::free_port());
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &["--zenoh-listen", &endpoint]);
    // The postcard client first: it also waits for the service to be alive.
    let postcard = ZenohClient::connect(std::slice::from_ref(&endpoint), "s2/sim", &sim.token).unwrap();
    let session =
        zenoh::open(s2_client::session_config(None, &[], std::slice::from_ref(&endpoint)).unwrap()).wait().unwrap();
    // One JSON query: every reply must be JSON-encoded; their payloads as JSON values.
    let ask = |key: &str, payload: Option<String>| -> Vec<serde_json::Value> {
        let get = session.get(key).attachment(sim.token.as_str()).encoding(Encoding::APPLICATION_JSON);
        let replies = match payload {
            Some(payload) => get.payload(payload),
            None => get,
        }
        .consolidation(zenoh::query::ConsolidationMode::None)
        .timeout(Duration::from_secs(10))
        .wait()
        .unwrap();
        let mut values = Vec::new();
        while let Ok(reply) = replies.recv() {
            let (encoding, bytes) = match reply.result() {
                Ok(sample) => (sample.encoding().clone(), sample.payload().to_bytes().into_owned()),
                Err(error) => (error.encoding().clone(), error.payload().to_bytes().into_owned()),
            };
            assert_eq!(encoding, Encoding::APPLICATION_JSON, "{key}");
            values.push(serde_json::from_slice(&bytes).unwrap());
        }
        values
    };
    let mut job = serde_json::to_value(wta5(1_000_000)).unwrap();
    let refused =
        ask("s2/sim/submit", Some(format!(r#"{{"target": "sim", "job": {job}, "live": {{"tick_us": "fast"}}}}"#)));
    assert_eq!(refused[0]["error"]["code"], "bad_request", "{refused:?}");
    assert_eq!(refused[0]["error"]["field"], "live.tick_us", "{refused:?}");
    job["network"]["populations"][0]["size"] = 0.into();
    let refused = ask("s2/sim/submit", Some(format!(r#"{{"target": "sim", "job": {job}}}"#)));
    assert_eq!(refused[0]["error"]["code"], "invalid_job", "{refused:?}");
    assert_eq!(refused[0]["error"]["field"], "job.network.populations[0].size", "{refused:?}");
    job["network"]["populations"][0]["size"] = 5.into();

    let submitted = ask(
        "s2/sim/submit",
        Some(format!(r#"{{"target": "sim", "job": {job}, "live": {{"tick_us": 1000, "lease_ms": 500}}}}"#)),
    );
    let status = &submitted[0]["job"];
    assert_eq!(status["publication_encoding"], "json", "{submitted:?}");
    let (id, owner) = (status["id"].as_str().unwrap(), status["owner"].as_str().unwrap());
    // Ring channels: a full FIFO channel would hold up the session's every subscriber.
    let ring = || zenoh::handlers::RingChannel::new(64);
    let spikes =
        session.declare_subscriber(format!("s2/sim/owners/{owner}/jobs/{id}/spikes")).with(ring()).wait().unwrap();
    let events =
        session.declare_subscriber(format!("s2/sim/owners/{owner}/jobs/{id}/events")).with(ring()).wait().unwrap();
    // The owner's keep-alives, in JSON, hold the lease until they stop.
    let keeping = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let keeper = {
        let (session, keeping, key, token) =
            (session.clone(), keeping.clone(), format!("s2/sim/jobs/{id}/input"), sim.token.clone());
        std::thread::spawn(move || {
            for seq in 1.. {
                if !keeping.load(std::sync::atomic::Ordering::SeqCst) {
                    break;
                }
                let message = format!(r#"{{"seq": {seq}, "input": "keep_alive"}}"#);
                session
                    .put(&key, message)
                    .encoding(Encoding::APPLICATION_JSON)
                    .attachment(token.as_str())
                    .wait()
                    .unwrap();
                std::thread::sleep(Duration::from_millis(100));
            }
        })
    };
    let kick = r#"{"seq": 0, "input": {"inject": {"population": "kick", "neurons": [0]}}}"#;
    session
        .put(format!("s2/sim/jobs/{id}/input"), kick)
        .encoding(Encoding::APPLICATION_JSON)
        .attachment(sim.token.as_str())
        .wait()
        .unwrap();
    let sample = spikes.recv_timeout(Duration::from_secs(10)).unwrap().expect("a spike batch is published");
    assert_eq!(*sample.encoding(), Encoding::APPLICATION_JSON);
    let batch: s2_proto::SpikeBatch = serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
    assert_eq!(batch.step_end, batch.step_start + 1);
    // A query without a payload but with the JSON encoding is answered in JSON.
    let applied = Instant::now();
    loop {
        let status = ask(&format!("s2/sim/jobs/{id}/status"), None);
        if status[0]["job"]["live"]["inputs_applied"] == 1 {
            break;
        }
        assert!(applied.elapsed() < Duration::from_secs(10), "the JSON input was not applied: {status:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
    // A postcard client follows the JSON-publishing job live: it decodes each publication by
    // its encoding.
    let follower_endpoint = endpoint.clone();
    let (follow_id, follow_token) = (id.to_string(), sim.token.clone());
    let follower = std::thread::spawn(move || {
        let client = ZenohClient::connect(&[follower_endpoint], "s2/sim", &follow_token).unwrap();
        let mut seqs = Vec::new();
        client.follow(&follow_id, 0, &mut |batch| seqs.push(batch.seq)).map(|()| seqs)
    });
    std::thread::sleep(Duration::from_millis(300));
    keeping.store(false, std::sync::atomic::Ordering::SeqCst);
    keeper.join().unwrap();
    let ended = wait_for(&postcard, id, |s| s.state.is_terminal());
    assert_eq!(ended.reason, Some(Reason::LeaseExpired), "{ended:?}");
    let followed = follower.join().unwrap().expect("followed to the end");
    assert_eq!(followed, (0..ended.batches).collect::<Vec<_>>(), "every batch, in order");
    let event = events.recv_timeout(Duration::from_secs(5)).unwrap().expect("its events are published");
    assert_eq!(*event.encoding(), Encoding::APPLICATION_JSON);
    // The stored batches in JSON, from a sequence number given as JSON; the postcard client
    // reads the same ones in postcard.
    let stored = ask(&format!("s2/sim/jobs/{id}/batches"), Some("2".into()));
    let over_postcard = postcard.batches(id, 2).unwrap();
    assert_eq!(stored.len(), over_postcard.len());
    assert_eq!(serde_json::from_value::<s2_proto::SpikeBatch>(stored[0].clone()).unwrap(), over_postcard[0]);
    let refused = ask(&format!("s2/sim/jobs/{id}/batches"), Some(r#""two""#.into()));
    assert_eq!(refused[0]["error"]["field"], "from_seq", "{refused:?}");
    assert_eq!(postcard.status(id).unwrap().publication_encoding, s2_proto::codec::PayloadEncoding::Json);
}
