//! Board sessions on the real binaries: `s2 session` opens one on the gateway's emulated board,
//! its runs (each with a new stimulus) equal the same jobs on the CPU twin bit for bit, and a
//! gateway killed during a session closes it at its restart, its finished runs kept.

use s2_client::JobService;
use s2_e2e::{binary, root, scratch, start_service, wait_for, Endpoint};
use s2_engine::seqgen::{design, SeqGenParams};
use s2_proto::service::{JobState, Reason, SessionEnd, SessionState, SessionStatus, Submission, Target};
use s2_proto::{codec, Job, RunResult};
use std::process::Command;
use std::time::{Duration, Instant};

/// `s2 ARGS` against `service`: its standard output, the command having succeeded.
fn s2(service: &Endpoint, args: &[&str]) -> String {
    let out = Command::new(binary("s2"))
        .current_dir(root())
        .env("S2_TOKEN", &service.token)
        .args(args)
        .args(["--url", &service.url])
        .output()
        .unwrap();
    assert!(out.status.success(), "s2 {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// The 5-node WTA kicked at step `kick` (a new stimulus for each run).
fn kicked_at(kick: u32) -> Job {
    let mut job: serde_json::Value = serde_json::from_str(include_str!("../../examples/wta5.json")).unwrap();
    job["stimulus"][0]["generators"][0]["times"][1]["steps"] = serde_json::json!([kick]);
    codec::job_from_json(&job.to_string()).unwrap()
}

fn result(service: &Endpoint, id: &str) -> RunResult {
    service.client().result(id).unwrap()
}

fn observable(result: &RunResult) -> impl PartialEq + std::fmt::Debug {
    let voltages: Vec<_> = result.voltages.iter().map(s2_proto::VoltageTrace::bits).collect();
    (result.batches.clone(), voltages)
}

fn session(service: &Endpoint, id: &str) -> SessionStatus {
    service.client().session(id).unwrap()
}

#[test]
fn runs_in_a_board_session_equal_the_twin_and_a_killed_gateway_closes_it_keeping_its_runs() {
    let dir = scratch("sessions");
    let data = dir.join("gw");
    let (gateway_process, gateway) = start_service("s2-gateway", &data, &[]);
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &[]);
    let id =
        s2(&gateway, &["session", "open", "--target", "board", "--idle-s", "60", "--wait", "20"]).trim().to_string();
    assert_eq!(session(&gateway, &id).state, SessionState::Open);
    let mut finished = Vec::new();
    for kick in [40, 100, 160] {
        let job = kicked_at(kick);
        let path = dir.join(format!("kick{kick}.json"));
        std::fs::write(&path, codec::to_json(&job)).unwrap();
        let run = s2(&gateway, &["session", "run", &id, path.to_str().unwrap()]).trim().to_string();
        let status = wait_for(&gateway.client(), &run, |s| s.state.is_terminal());
        assert_eq!((status.state, status.runs_on), (JobState::Completed, Some(Target::Board)), "{status:?}");
        let twin = sim.client().submit(&Submission::new(Target::Sim, job)).unwrap().id;
        assert_eq!(wait_for(&sim.client(), &twin, |s| s.state.is_terminal()).state, JobState::Completed);
        assert_eq!(observable(&result(&gateway, &run)), observable(&result(&sim, &twin)), "kick at {kick}");
        finished.push(run);
    }
    let listed = s2(&gateway, &["session", "list"]);
    assert!(listed.contains(&id) && listed.contains("open") && listed.contains("3 runs"), "{listed}");
    // A long run under way when the gateway is killed.
    let long = Submission {
        session: Some(id.clone()),
        ..Submission::new(Target::Board, design(&SeqGenParams::sized(256, 20_000)).unwrap().job)
    };
    let long = gateway.client().submit(&long).unwrap().id;
    wait_for(&gateway.client(), &long, |s| matches!(s.state, JobState::Running | JobState::Reading));
    let mut gateway_process = gateway_process;
    gateway_process.0.kill().unwrap();
    gateway_process.0.wait().unwrap();
    let (_restarted, gateway) = start_service("s2-gateway", &data, &[]);
    let closed = session(&gateway, &id);
    assert_eq!((closed.state, closed.ended), (SessionState::Closed, Some(SessionEnd::Interrupted)), "{closed:?}");
    assert_eq!(closed.runs, 4);
    let interrupted = gateway.client().status(&long).unwrap();
    assert_eq!((interrupted.state, interrupted.reason), (JobState::Failed, Some(Reason::Interrupted)));
    for run in &finished {
        assert_eq!(gateway.client().status(run).unwrap().state, JobState::Completed, "a finished run is kept");
        assert!(!result(&gateway, run).batches.is_empty());
    }
    // A closed session takes no run; a new one opens on the restarted gateway.
    let refused = Command::new(binary("s2"))
        .env("S2_TOKEN", &gateway.token)
        .args(["session", "run", &id, "-", "--url", &gateway.url])
        .stdin(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .and_then(|mut child| {
            use std::io::Write;
            child.stdin.take().unwrap().write_all(codec::to_json(&kicked_at(40)).as_bytes())?;
            child.wait_with_output()
        })
        .unwrap();
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("closed"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
    let again = s2(&gateway, &["session", "open", "--wait", "20"]).trim().to_string();
    let started = Instant::now();
    s2(&gateway, &["session", "close", &again]);
    while session(&gateway, &again).state != SessionState::Closed {
        assert!(started.elapsed() < Duration::from_secs(10), "the session did not close");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(session(&gateway, &again).ended, Some(SessionEnd::Closed));
}

#[test]
fn over_zenoh_a_user_opens_runs_in_and_closes_a_session_that_another_user_cannot_reach() {
    let dir = scratch("sessions_zenoh");
    let (ada_token, tokens, ada_entry) = s2_e2e::lab_router::token_file(&dir, &["--user", "ada"]);
    let (bob_token, _, bob_entry) = s2_e2e::lab_router::token_file(&dir, &["--user", "bob"]);
    std::fs::write(&tokens, format!("{ada_entry}\n{bob_entry}")).unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", s2_e2e::free_port());
    let (_sim, _) =
        start_service("s2-sim", &dir.join("sim"), &["--tokens", tokens.to_str().unwrap(), "--zenoh-listen", &endpoint]);
    let connect =
        |token: &str| s2_client::ZenohClient::connect(std::slice::from_ref(&endpoint), "s2/sim", token).unwrap();
    let (ada, bob) = (connect(&ada_token), connect(&bob_token));
    let request =
        s2_proto::service::SessionRequest { target: Target::Sim, idle_ms: Some(30_000), ..Default::default() };
    let id = ada.open_session(&request).unwrap().id;
    let started = Instant::now();
    while ada.session_status(&id).unwrap().state != SessionState::Open {
        assert!(started.elapsed() < Duration::from_secs(10), "the session did not open");
        std::thread::sleep(Duration::from_millis(20));
    }
    let code = |error: s2_client::ClientError| match error {
        s2_client::ClientError::Api(api) => (api.code.as_str().to_string(), api.field),
        other => panic!("{other}"),
    };
    let session = Some("session".to_string());
    // Bob can neither see, run in nor close Ada's session.
    let stranger = Submission { session: Some(id.clone()), ..Submission::new(Target::Sim, kicked_at(40)) };
    assert_eq!(code(bob.submit(&stranger).unwrap_err()), ("not_found".into(), session.clone()));
    assert_eq!(code(bob.session_status(&id).unwrap_err()).0, "not_found");
    assert_eq!(code(bob.close_session(&id).unwrap_err()).0, "not_found");
    let run = ada.submit(&stranger).unwrap().id;
    assert_eq!(wait_for(&ada, &run, |s| s.state.is_terminal()).state, JobState::Completed);
    assert_eq!(ada.close_session(&id).unwrap().id, id);
    let started = Instant::now();
    while ada.session_status(&id).unwrap().state != SessionState::Closed {
        assert!(started.elapsed() < Duration::from_secs(10), "the session did not close");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(code(ada.submit(&stranger).unwrap_err()), ("already_ended".into(), session));
}
