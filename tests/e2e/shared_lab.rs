//! The shared lab: bearer tokens and owner isolation over HTTP and zenoh, tokens re-read on
//! SIGHUP, refusing to serve beyond loopback without tokens, admin actions, board quarantine,
//! metrics, and services joined only through a zenoh router.

use s2_client::{ClientError, JobService, ZenohClient};
use s2_e2e::{binary, run, scratch, sha256_hex, start_service, wait_for, Endpoint};
use s2_proto::service::{AdminState, ApiError, JobState, JobStatus, Submission, Target};
use s2_proto::{codec, Job};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

fn job(steps: u32) -> Job {
    let mut job: Job = codec::job_from_json(include_str!("../../examples/wta5.json")).unwrap();
    job.run.steps = steps;
    job
}

fn submission(target: Target, job: Job) -> Submission {
    Submission::new(target, job)
}

/// The answer of a request: its HTTP status and body.
fn call(request: ureq::Request, body: Option<&str>) -> (u16, String) {
    let answer = match body {
        Some(body) => request.send_string(body),
        None => request.call(),
    };
    match answer {
        Ok(r) => (r.status(), r.into_string().unwrap()),
        Err(ureq::Error::Status(code, r)) => (code, r.into_string().unwrap()),
        Err(e) => panic!("{e}"),
    }
}

fn refusal(request: ureq::Request, body: Option<&str>) -> (u16, String) {
    let (code, text) = call(request, body);
    let error: ApiError = codec::from_json(&text).unwrap_or_else(|e| panic!("{code} {text}: {e}"));
    (code, error.code.as_str().to_string())
}

fn submit(api: &Endpoint, submission: &Submission) -> JobStatus {
    let (code, text) = call(api.request("POST", "/v1/jobs"), Some(&codec::to_json(submission)));
    assert_eq!(code, 201, "{text}");
    codec::from_json(&text).unwrap()
}

/// A tokens file: ada and bob are users of group `lab` (at most 400 steps per job), bob may
/// queue one job, root is an admin.
fn write_tokens(path: &Path, extra: &str) {
    let mut text = String::from("[group.lab]\nmax_steps_per_job = 400\n\n[user.bob]\nmax_queued_per_user = 1\n\n");
    for (user, role, group) in [("ada", "user", "\"lab\""), ("bob", "user", "\"lab\""), ("root", "admin", "\"lab\"")] {
        let token = format!("{user}-token");
        text.push_str(&format!(
            "[[token]]\nuser = \"{user}\"\ngroup = {group}\nrole = \"{role}\"\nsha256 = \"{}\"\n\n",
            sha256_hex(&token)
        ));
    }
    text.push_str(extra);
    std::fs::write(path, text).unwrap();
}

#[test]
fn tokens_isolate_users_over_http_and_zenoh_and_sighup_rereads_them() {
    let dir = scratch("lab_tokens");
    let tokens = dir.join("tokens.toml");
    write_tokens(&tokens, "");
    let endpoint = format!("tcp/127.0.0.1:{}", s2_e2e::free_port());
    let (sim_process, sim) = start_service(
        "s2-sim",
        &dir.join("sim"),
        &["--tokens", tokens.to_str().unwrap(), "--zenoh-listen", &endpoint, "--workers", "1"],
    );
    assert!(!dir.join("sim/local-token").exists(), "no local token beside a tokens file");
    let (ada, bob, root) = (sim.as_token("ada-token"), sim.as_token("bob-token"), sim.as_token("root-token"));

    // No token, an unknown token.
    assert_eq!(refusal(ureq::get(&format!("{sim}/v1/jobs")), None), (401, "unauthorized".into()));
    assert_eq!(refusal(sim.as_token("guess").request("GET", "/v1/jobs"), None), (401, "unauthorized".into()));
    let body = codec::to_json(&submission(Target::Sim, job(100)));
    assert_eq!(refusal(ureq::post(&format!("{sim}/v1/jobs")), Some(&body)), (401, "unauthorized".into()));

    // The owner is the token's user, whatever the submission says.
    let mut claimed = submission(Target::Sim, job(300));
    claimed.owner = "bob".into();
    let adas = submit(&ada, &claimed);
    assert_eq!(adas.owner, "ada");
    // Another user's job is not found, as an unknown one is: its id does not leak.
    for (method, path) in [
        ("GET", format!("/v1/jobs/{}", adas.id)),
        ("DELETE", format!("/v1/jobs/{}", adas.id)),
        ("GET", format!("/v1/jobs/{}/spikes", adas.id)),
        ("GET", format!("/v1/jobs/{}/result", adas.id)),
    ] {
        assert_eq!(refusal(bob.request(method, &path), None), (404, "not_found".into()), "{method} {path}");
    }
    let (_, text) = call(bob.request("GET", "/v1/jobs?owner=ada"), None);
    assert_eq!(codec::from_json::<Vec<JobStatus>>(&text).unwrap(), []);
    let (_, text) = call(root.request("GET", "/v1/jobs"), None);
    assert_eq!(codec::from_json::<Vec<JobStatus>>(&text).unwrap().len(), 1);
    // Group and user quotas from the tokens file.
    let (code, text) = call(bob.request("POST", "/v1/jobs"), Some(&codec::to_json(&submission(Target::Sim, job(500)))));
    assert_eq!(code, 429);
    assert_eq!(codec::from_json::<ApiError>(&text).unwrap().field.as_deref(), Some("max_steps_per_job"));
    // Admin actions are for admins.
    assert_eq!(refusal(bob.request("GET", "/v1/admin"), None), (403, "forbidden".into()));
    assert_eq!(refusal(bob.request("POST", "/v1/admin/pause"), Some("")), (403, "forbidden".into()));
    let (code, text) = call(root.request("GET", "/v1/admin"), None);
    assert_eq!(code, 200, "{text}");
    assert!(!codec::from_json::<AdminState>(&text).unwrap().paused);

    // The same over zenoh: the token is the queries' attachment.
    let api = |error: ClientError| match error {
        ClientError::Api(e) => e.code.as_str().to_string(),
        other => panic!("expected an API error, got {other}"),
    };
    let nobody = ZenohClient::connect(std::slice::from_ref(&endpoint), "s2/sim", "").unwrap();
    assert_eq!(api(nobody.list().unwrap_err()), "unauthorized");
    let bob_z = ZenohClient::connect(std::slice::from_ref(&endpoint), "s2/sim", "bob-token").unwrap();
    assert_eq!(api(bob_z.status(&adas.id).unwrap_err()), "not_found");
    assert_eq!(api(bob_z.cancel(&adas.id).unwrap_err()), "not_found");
    assert_eq!(api(bob_z.batches(&adas.id, 0).unwrap_err()), "not_found");
    assert_eq!(api(bob_z.admin("drain").unwrap_err()), "forbidden");
    assert!(bob_z.list().unwrap().is_empty());
    let ada_z = ZenohClient::connect(std::slice::from_ref(&endpoint), "s2/sim", "ada-token").unwrap();
    assert_eq!(wait_for(&ada_z, &adas.id, |s| s.state.is_terminal()).state, JobState::Completed);
    let root_z = ZenohClient::connect(&[endpoint], "s2/sim", "root-token").unwrap();
    assert!(root_z.admin("drain").unwrap().draining);
    assert_eq!(api(ada_z.submit(&submission(Target::Sim, job(100))).unwrap_err()), "draining");
    assert!(!root_z.admin("resume").unwrap().draining);

    // A token made by `s2 token`, added to the file, is accepted after SIGHUP.
    let out = run(Command::new(binary("s2")).args(["token", "--user", "cy", "--group", "lab"]));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stderr = String::from_utf8_lossy(&out.stderr);
    let cy_token = stderr.trim().rsplit(' ').next().unwrap().to_string();
    let cy = sim.as_token(&cy_token);
    assert_eq!(refusal(cy.request("GET", "/v1/jobs"), None), (401, "unauthorized".into()));
    write_tokens(&tokens, &String::from_utf8_lossy(&out.stdout));
    let hup = Command::new("kill").args(["-HUP", &sim_process.0.id().to_string()]).status().unwrap();
    assert!(hup.success());
    let deadline = Instant::now() + Duration::from_secs(10);
    while call(cy.request("GET", "/v1/jobs"), None).0 != 200 {
        assert!(Instant::now() < deadline, "the new token was not accepted after SIGHUP");
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(submit(&cy, &submission(Target::Sim, job(100))).owner, "cy");
}

#[test]
fn without_tokens_a_service_refuses_to_serve_beyond_loopback_and_prints_a_local_token() {
    let dir = scratch("lab_exposed");
    let out =
        run(Command::new(binary("s2-sim")).args(["--listen", "0.0.0.0:0", "--no-zenoh", "--data"]).arg(dir.join("a")));
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("refusing to serve beyond loopback (HTTP 0.0.0.0:0) without a tokens file"), "{stderr}");
    let out = run(Command::new(binary("s2-gateway"))
        .args(["--listen", "127.0.0.1:0", "--zenoh-listen", "tcp/0.0.0.0:0", "--data"])
        .arg(dir.join("b")));
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("zenoh tcp/0.0.0.0:0"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // On loopback it makes a local admin token, prints it, and keeps it for its restarts.
    use std::io::BufRead;
    let data = dir.join("c");
    let mut child = Command::new(binary("s2-sim"))
        .args(["--listen", "127.0.0.1:0", "--no-zenoh", "--data"])
        .arg(&data)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = std::io::BufReader::new(child.stdout.take().unwrap()).lines();
    let _service = s2_e2e::Running(child);
    let url = lines.next().unwrap().unwrap().rsplit("listening on ").next().unwrap().to_string();
    let printed = lines.next().unwrap().unwrap();
    let kept = std::fs::read_to_string(data.join("local-token")).unwrap();
    assert!(printed.starts_with(&format!("local admin token: {}", kept.trim())), "{printed}");
    let local = Endpoint { url, token: kept.trim().into() };
    assert_eq!(call(local.request("GET", "/v1/admin"), None).0, 200);
}

#[test]
fn a_faulty_board_is_quarantined_any_jobs_run_on_the_cpu_twin_and_an_admin_releases_it() {
    let dir = scratch("lab_quarantine");
    let (_board, board) = s2_e2e::start_board_emulator(&["--drop", "1.0"]);
    let (_gateway, gateway) =
        start_service("s2-gateway", &dir.join("gw"), &["--board", &board, "--quarantine-after", "2"]);
    let client = s2_client::HttpClient::new(&gateway.url).with_token(&gateway.token);
    let any = client.submit(&submission(Target::Any, job(200))).unwrap();
    let done = wait_for(&client, &any.id, |s| s.state.is_terminal());
    assert_eq!((done.state, done.runs_on, done.attempts), (JobState::Completed, Some(Target::Sim), 3), "{done:?}");
    let state = client.admin("state").unwrap();
    assert!(state.quarantined && state.consecutive_faults == 2, "{state:?}");
    assert!(state.quarantine_reason.as_deref().unwrap_or("").contains("2 board faults in a row"), "{state:?}");
    // A job for the board itself waits while the board is out of service.
    let waiting = client.submit(&submission(Target::Board, job(200))).unwrap();
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(client.status(&waiting.id).unwrap().state, JobState::Queued);

    let metrics = gateway.request("GET", "/metrics").call().unwrap().into_string().unwrap();
    let service = ("service", "s2-gateway");
    for (name, labels, value) in [
        ("s2_board_faults_total", &[service][..], "2"),
        ("s2_board_quarantined", &[service], "1"),
        ("s2_queued_jobs", &[service, ("owner", "*")], "*"),
        ("s2_phase_seconds_count", &[service, ("phase", "mapping")], "2"),
        ("s2_phase_seconds_bucket", &[service, ("phase", "running"), ("le", "+Inf")], "1"),
        ("s2_board_utilisation", &[service], "*"),
    ] {
        assert!(has_series(&metrics, name, labels, value), "{name} {labels:?} {value} missing from\n{metrics}");
    }

    let out = run(Command::new(binary("s2"))
        .args(["admin", "release", "--url", &gateway.url])
        .env("S2_TOKEN", &gateway.token));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("board quarantined false"));
    // Back in service, the (still faulty) board takes the waiting job again.
    let status = wait_for(&client, &waiting.id, |s| s.state != JobState::Queued);
    assert_ne!(status.state, JobState::Queued);
}

/// A zenoh router on a free loopback port, configured by `deploy/zenoh-router.json5`.
/// Whether the exposition `text` has the series `name` with exactly `labels` (in any order: the
/// format does not order them) and `value`; `*` stands for any label value or any value.
fn has_series(text: &str, name: &str, labels: &[(&str, &str)], value: &str) -> bool {
    text.lines().any(|line| {
        let Some((series, found)) = line.rsplit_once(' ') else { return false };
        let (found_name, found_labels) = series.split_once('{').unwrap_or((series, "}"));
        let found_labels: Vec<(&str, &str)> = found_labels
            .trim_end_matches('}')
            .split("\",")
            .filter(|pair| !pair.is_empty())
            .filter_map(|pair| pair.split_once("=\""))
            .map(|(key, val)| (key, val.trim_end_matches('"')))
            .collect();
        found_name == name
            && (value == "*" || found == value)
            && found_labels.len() == labels.len()
            && labels.iter().all(|(key, val)| found_labels.iter().any(|(k, v)| k == key && (*val == "*" || v == val)))
    })
}

fn start_router() -> (zenoh::Session, String) {
    use zenoh::Wait;
    let mut config = zenoh::Config::from_file(s2_e2e::root().join("deploy/zenoh-router.json5")).unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", s2_e2e::free_port());
    config.insert_json5("listen/endpoints", &format!("[\"{endpoint}\"]")).unwrap();
    (zenoh::open(config).wait().unwrap(), endpoint)
}

#[test]
fn services_joined_only_through_the_router_serve_a_client_identically() {
    // The other router examples are valid zenoh configurations too.
    for example in ["deploy/zenoh-router-acl.json5", "deploy/zenoh-router-tls.json5"] {
        zenoh::Config::from_file(s2_e2e::root().join(example)).unwrap_or_else(|e| panic!("{example}: {e}"));
    }
    let dir = scratch("lab_router");
    let (_router, router) = start_router();
    // Neither service listens: each connects to the router only.
    let (_gateway, gateway) = start_service("s2-gateway", &dir.join("gw"), &["--zenoh-connect", &router]);
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &["--zenoh-connect", &router]);
    // The client is a third process, `s2`, that knows only the router.
    let s2 = |service: &Endpoint, args: &[&str]| {
        let out = run(Command::new(binary("s2"))
            .current_dir(s2_e2e::root())
            .args(args)
            .args(["--via", "zenoh", "--zenoh", &router])
            .env("S2_TOKEN", &service.token));
        assert!(out.status.success(), "s2 {args:?}: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let on_board = s2(&gateway, &["submit", "examples/wta5.json", "--target", "board", "--follow"]);
    let on_sim = s2(&sim, &["submit", "examples/wta5.json", "--target", "sim", "--follow"]);
    let board_spikes = s2(&gateway, &["spikes", on_board.trim(), "--zenoh-prefix", "s2/gateway"]);
    let sim_spikes = s2(&sim, &["spikes", on_sim.trim(), "--zenoh-prefix", "s2/sim"]);
    assert!(board_spikes.lines().count() > 0);
    assert_eq!(board_spikes, sim_spikes, "board and CPU twin through the router");
    // A robot's path through the router: `s2 live` holds the lease with its liveliness token
    // (the job starts only once the service sees it), its input lines reach the service, and the
    // board's and the CPU twin's live runs give the same spikes.
    let steer = dir.join("steer.ndjson");
    std::fs::write(
        &steer,
        "{\"step\": 100, \"input\": {\"inject\": {\"population\": \"input\", \"neurons\": [0]}}}\n\
         {\"step\": 250, \"input\": {\"inject\": {\"population\": \"input\", \"neurons\": [0]}}}\n",
    )
    .unwrap();
    let relay_steps = |service: &Endpoint, target: &str, prefix: &str| -> Vec<u32> {
        let steer = steer.to_str().unwrap();
        let out = s2(
            service,
            &["live", "examples/relay.json", "--target", target, "--zenoh-prefix", prefix, "--inputs", steer],
        );
        out.lines()
            .filter_map(|line| match serde_json::from_str(line) {
                Ok(s2_proto::StreamRecord::Batch(batch)) => {
                    Some(batch.spikes.iter().map(|s| s.step).collect::<Vec<_>>())
                }
                _ => None,
            })
            .flatten()
            .collect()
    };
    assert_eq!(relay_steps(&gateway, "board", "s2/gateway"), [101, 251], "live on the board through the router");
    assert_eq!(relay_steps(&sim, "sim", "s2/sim"), [101, 251], "live on the CPU twin through the router");
    // Each service's token is its own: the gateway's token means nothing to the sim.
    let out = run(Command::new(binary("s2"))
        .args(["queue", "--via", "zenoh", "--zenoh", &router, "--zenoh-prefix", "s2/sim"])
        .env("S2_TOKEN", &gateway.token));
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unauthorized"), "{}", String::from_utf8_lossy(&out.stderr));
}

/// `s2 router` on `endpoint`, with the lab's router configuration; returns it once it listens.
fn start_router_process(endpoint: &str) -> s2_e2e::Running {
    use std::io::BufRead;
    let mut child = Command::new(binary("s2"))
        .current_dir(s2_e2e::root())
        .args(["router", "--config", "deploy/zenoh-router.json5", "--listen", endpoint])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::inherit())
        .spawn()
        .expect("start s2 router");
    let stdout = child.stdout.take().unwrap();
    let running = s2_e2e::Running(child);
    let mut line = String::new();
    std::io::BufReader::new(stdout).read_line(&mut line).unwrap();
    assert!(line.trim().ends_with(endpoint), "unexpected first line {line:?}");
    running
}

#[test]
fn a_router_killed_and_restarted_loses_the_lab_nothing() {
    let dir = scratch("lab_router_restart");
    let router = format!("tcp/127.0.0.1:{}", s2_e2e::free_port());
    let mut first_router = start_router_process(&router);
    // The gateway and the simulation service reach zenoh only through the router.
    let (_gateway, gateway) = start_service("s2-gateway", &dir.join("gw"), &["--zenoh-connect", &router]);
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &["--zenoh-connect", &router]);
    let robot = ZenohClient::connect(std::slice::from_ref(&router), "s2/gateway", &gateway.token).unwrap();
    let before = robot.submit(&submission(Target::Board, job(300))).unwrap();
    assert_eq!(wait_for(&robot, &before.id, |s| s.state.is_terminal()).state, JobState::Completed);

    // kill -9 the router. Nothing of the lab's state lives in it: HTTP keeps taking jobs.
    first_router.0.kill().unwrap();
    first_router.0.wait().unwrap();
    let http = s2_client::HttpClient::new(&sim.url).with_token(&sim.token);
    let during = http.submit(&submission(Target::Sim, job(300))).unwrap();
    assert!(robot.status(&before.id).is_err(), "no router, no answer over zenoh");

    // A router on the same endpoint: the services and the robot's session connect again on
    // their own, and every job is there with all its spikes.
    let _second_router = start_router_process(&router);
    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        match robot.status(&before.id) {
            Ok(status) => break status,
            Err(e) => assert!(Instant::now() < deadline, "the robot's session never reached the gateway again: {e}"),
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    assert_eq!(status.state, JobState::Completed);
    let sim_over_zenoh = ZenohClient::connect(std::slice::from_ref(&router), "s2/sim", &sim.token).unwrap();
    assert_eq!(wait_for(&sim_over_zenoh, &during.id, |s| s.state.is_terminal()).state, JobState::Completed);
    let batches = |client: &dyn JobService, id: &str| {
        let mut batches = Vec::new();
        client.follow(id, 0, &mut |batch| batches.push(batch)).unwrap();
        batches
    };
    let over_http = |service: &Endpoint, id: &str| {
        batches(&s2_client::HttpClient::new(&service.url).with_token(&service.token), id)
    };
    assert_eq!(batches(&robot, &before.id), over_http(&gateway, &before.id));
    assert_eq!(batches(&sim_over_zenoh, &during.id), over_http(&sim, &during.id));
    // And new work flows through the new router, bit for bit the CPU twin's.
    let after = robot.submit(&submission(Target::Board, job(300))).unwrap();
    assert_eq!(wait_for(&robot, &after.id, |s| s.state.is_terminal()).state, JobState::Completed);
    assert_eq!(batches(&robot, &after.id), batches(&sim_over_zenoh, &during.id));
}
