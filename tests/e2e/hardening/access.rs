//! Who may do what: metrics tokens, zenoh over mutual TLS, a router's access control, a
//! stranger's reach into another user's jobs, and idempotent retries.

use super::*;
use s2_e2e::lab_router::{certificates, token_file, LabRouter};

#[test]
fn a_metrics_token_made_by_s2_token_reads_the_metrics_and_nothing_else() {
    let dir = scratch("hardening_metrics_token");
    let (token, tokens, entry) = token_file(&dir, &["--user", "prom", "--metrics"]);
    assert!(entry.contains("role = \"metrics\""), "{entry}");
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &["--tokens", tokens.to_str().unwrap()]);
    let prometheus = sim.as_token(&token);
    let (status, text) = answer(prometheus.request("GET", "/metrics"), None);
    assert_eq!(status, 200, "{text}");
    assert!(text.contains("s2_jobs{") && !text.contains("owner="), "{text}");
    assert_eq!(answer(prometheus.request("GET", "/v1/board"), None).0, 403);
    assert_eq!(answer(prometheus.request("GET", "/v1/jobs"), None).0, 403);
    assert_eq!(answer(sim.as_token("guess").request("GET", "/metrics"), None).0, 401);
}

#[test]
fn zenoh_over_tls_with_mutual_certificates_serves_a_client_with_one_and_refuses_a_client_without() {
    use s2_client::JobService;
    let dir = scratch("hardening_zenoh_tls");
    certificates(&dir, &["service", "user"]);
    let at = |file: &str| dir.join(file).display().to_string();
    let endpoint = format!("tls/127.0.0.1:{}", s2_e2e::free_port());
    let service_config = dir.join("service.json5");
    std::fs::write(
        &service_config,
        json!({
            "mode": "peer",
            "listen": {"endpoints": [endpoint]},
            "transport": {"link": {"tls": {
                "root_ca_certificate": at("ca.pem"),
                "listen_private_key": at("service.key"),
                "listen_certificate": at("service.pem"),
                "enable_mtls": true,
            }}},
        })
        .to_string(),
    )
    .unwrap();
    let client_config = |name: &str, certificate: bool| {
        let mut tls = json!({"root_ca_certificate": at("ca.pem")});
        if certificate {
            tls["enable_mtls"] = json!(true);
            tls["connect_private_key"] = json!(at("user.key"));
            tls["connect_certificate"] = json!(at("user.pem"));
        }
        let path = dir.join(name);
        let config =
            json!({"mode": "client", "connect": {"endpoints": [endpoint]}, "transport": {"link": {"tls": tls}}});
        std::fs::write(&path, config.to_string()).unwrap();
        path
    };
    // A zenoh configuration file needs a tokens file.
    let (token, tokens, _) = token_file(&dir, &["--user", "ana"]);
    let (_sim, _) = start_service(
        "s2-sim",
        &dir.join("sim"),
        &["--tokens", tokens.to_str().unwrap(), "--zenoh-config", service_config.to_str().unwrap()],
    );

    let with = client_config("user.json5", true);
    let client = s2_client::ZenohClient::connect_with(Some(&with), &[], "s2/sim", &token).expect("mTLS connects");
    let job: Job = codec::job_from_json(include_str!("../../../examples/wta5.json")).unwrap();
    let submitted = client.submit(&Submission::new(Target::Sim, job)).unwrap();
    assert_eq!(wait_for(&client, &submitted.id, |s| s.state.is_terminal()).state, JobState::Completed);
    assert!(!client.batches(&submitted.id, 0).unwrap().is_empty());

    let without = client_config("anonymous.json5", false);
    let refused = s2_client::ZenohClient::connect_with(Some(&without), &[], "s2/sim", &token);
    assert!(refused.is_err(), "a client without a certificate reached the service");
}

/// Counts, by owner, the job publications a session hears under `s2/*/owners/**` (every job's,
/// as far as the router lets it hear).
struct Listener {
    _subscriber: zenoh::pubsub::Subscriber<()>,
    heard: std::sync::Arc<std::sync::Mutex<std::collections::BTreeMap<String, usize>>>,
}

impl Listener {
    fn on(session: &zenoh::Session) -> Listener {
        use zenoh::Wait;
        let heard = std::sync::Arc::new(std::sync::Mutex::new(std::collections::BTreeMap::new()));
        let counts = heard.clone();
        let subscriber = session
            .declare_subscriber("s2/*/owners/**")
            .callback(move |sample| {
                let key = sample.key_expr().as_str();
                let owner = key.split('/').skip_while(|chunk| *chunk != "owners").nth(1).unwrap_or("?");
                *counts.lock().unwrap().entry(owner.to_string()).or_insert(0) += 1;
            })
            .wait()
            .unwrap();
        Listener { _subscriber: subscriber, heard }
    }

    fn heard(&self) -> std::collections::BTreeMap<String, usize> {
        self.heard.lock().unwrap().clone()
    }
}

#[test]
fn through_a_router_with_access_control_users_cannot_serve_the_service_and_hear_only_their_own_jobs() {
    use s2_client::JobService;
    use zenoh::Wait;
    let dir = scratch("hardening_zenoh_acl");
    let router = LabRouter::start(&dir, true);
    let (_sim, ada_token, robot_token) = router.service();
    let session_file = |name: &str| router.session_file(name);

    // Another user's session tries to serve the service's keys, to fake its presence and to
    // hear every job.
    let (ada_file, robot_file) = (session_file("ada"), session_file("arm-robot"));
    let intruder = zenoh::open(zenoh::Config::from_file(&robot_file).unwrap()).wait().unwrap();
    let queried = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let counter = queried.clone();
    let _forged = intruder
        .declare_queryable("s2/sim/**")
        .callback(move |query| {
            counter.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            let _ = query.reply(query.key_expr().clone(), b"forged".to_vec()).wait();
        })
        .wait()
        .unwrap();
    let _fake_alive = intruder.liveliness().declare_token("s2/sim/alive").wait().unwrap();
    let robot_hears = Listener::on(&intruder);
    let ada_session = zenoh::open(zenoh::Config::from_file(&ada_file).unwrap()).wait().unwrap();
    let ada_hears = Listener::on(&ada_session);
    std::thread::sleep(std::time::Duration::from_millis(300));

    // Each user's client reaches the service alone: every answer decodes as the service's.
    let job: Job = codec::job_from_json(include_str!("../../../examples/wta5.json")).unwrap();
    let run_jobs = |file: &std::path::Path, token: &str, count: usize| {
        let client = s2_client::ZenohClient::connect_with(Some(file), &[], "s2/sim", token).unwrap();
        for _ in 0..count {
            let submission = Submission::new(Target::Sim, job.clone());
            let submitted = client.submit(&submission).unwrap();
            assert_eq!(wait_for(&client, &submitted.id, |s| s.state.is_terminal()).state, JobState::Completed);
            let mut followed = 0;
            client.follow(&submitted.id, 0, &mut |_| followed += 1).unwrap();
            assert!(followed > 0);
        }
    };
    run_jobs(&ada_file, &ada_token, 3);
    run_jobs(&robot_file, &robot_token, 1);
    std::thread::sleep(std::time::Duration::from_millis(500));
    assert_eq!(queried.load(std::sync::atomic::Ordering::SeqCst), 0, "the intruder's queryable got queries");
    // Each hears the events and spikes of their own jobs, and nothing of the other's.
    let (ada_heard, robot_heard) = (ada_hears.heard(), robot_hears.heard());
    assert!(ada_heard.keys().eq(["ada"]) && ada_heard["ada"] >= 3, "ada heard {ada_heard:?}");
    assert!(robot_heard.keys().eq(["arm-robot"]) && robot_heard["arm-robot"] >= 1, "arm-robot heard {robot_heard:?}");
}

#[test]
fn a_retried_submission_with_an_idempotency_key_gets_its_first_job_over_http_and_zenoh() {
    use s2_client::JobService;
    let dir = scratch("hardening_idempotency");
    let endpoint = format!("tcp/127.0.0.1:{}", s2_e2e::free_port());
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &["--zenoh-listen", &endpoint]);
    let small = format!(r#"{{"target":"sim","job":{}}}"#, include_str!("../../../examples/wta5.json"));
    let submit_with = |key: &str, body: &str| {
        answer(sim.request("POST", "/v1/jobs").set("idempotency-key", key), Some(body.as_bytes()))
    };
    let (status, text) = submit_with("retry-1", &small);
    assert_eq!(status, 201, "{text}");
    let first: JobStatus = codec::from_json(&text).unwrap();
    // The answer was lost (say): the same submission again is the same job.
    let (status, text) = submit_with("retry-1", &small);
    assert_eq!((status, codec::from_json::<JobStatus>(&text).unwrap().id), (201, first.id.clone()));
    assert_eq!(sim.client().list().unwrap().len(), 1, "one job");
    // The key with another job, a key that is none, or a header and a field that differ: refused.
    let mut other: serde_json::Value = serde_json::from_str(&small).unwrap();
    other["job"]["run"]["steps"] = json!(7);
    let refusal = |(status, text): (u16, String)| {
        let error: s2_proto::service::ApiError = serde_json::from_str(&text).unwrap();
        (status, error.code.as_str().to_string(), error.field)
    };
    let field = Some("idempotency_key".to_string());
    assert_eq!(
        refusal(submit_with("retry-1", &other.to_string())),
        (409, "idempotency_conflict".into(), field.clone())
    );
    assert_eq!(refusal(submit_with("a key", &small)), (400, "bad_request".into(), field.clone()));
    other["idempotency_key"] = json!("retry-2");
    assert_eq!(refusal(submit_with("retry-3", &other.to_string())), (400, "bad_request".into(), field));
    // Over zenoh the key is the submission's field, the same key space as HTTP's.
    let zenoh = s2_client::ZenohClient::connect(std::slice::from_ref(&endpoint), "s2/sim", &sim.token).unwrap();
    let job: Job = codec::job_from_json(include_str!("../../../examples/wta5.json")).unwrap();
    let keyed = Submission { idempotency_key: Some("retry-1".into()), ..Submission::new(Target::Sim, job.clone()) };
    assert_eq!(zenoh.submit(&keyed).unwrap().id, first.id);
    let fresh = Submission { idempotency_key: Some("zenoh-1".into()), ..Submission::new(Target::Sim, job) };
    let made = zenoh.submit(&fresh).unwrap();
    assert_eq!(zenoh.submit(&fresh).unwrap().id, made.id);
    assert_eq!(sim.client().list().unwrap().len(), 2);
}

#[test]
fn a_stranger_cannot_hold_another_users_live_job_through_a_router_with_or_without_access_control() {
    use s2_client::JobService;
    use zenoh::Wait;
    for acl in [true, false] {
        let dir = scratch(if acl { "hardening_lease_acl" } else { "hardening_lease_open" });
        let router = LabRouter::start(&dir, acl);
        let (_sim, ada_token, robot_token) = router.service();
        let owner =
            s2_client::ZenohClient::connect_with(Some(&router.session_file("ada")), &[], "s2/sim", &ada_token).unwrap();
        let mut job: Job = codec::job_from_json(include_str!("../../../examples/wta5.json")).unwrap();
        job.run.steps = 100_000;
        let live = s2_proto::live::Live { tick_us: Some(1000), lease_ms: 500, seqgen: None };
        let mut live_job =
            owner.start_live(&Submission { live: Some(live), ..Submission::new(Target::Sim, job) }).unwrap();
        let id = live_job.id.clone();
        wait_for(&owner, &id, |s| s.state == JobState::Running);

        // Another user learns every key the router shows it, holds a token on each and on every
        // lease-like key of the job, and sends keep-alives with its own token.
        let stranger = zenoh::open(zenoh::Config::from_file(router.session_file("arm-robot")).unwrap()).wait().unwrap();
        let mut seen: Vec<String> = Vec::new();
        if let Ok(replies) = stranger.liveliness().get("s2/**").timeout(std::time::Duration::from_secs(1)).wait() {
            while let Ok(reply) = replies.recv() {
                seen.extend(reply.result().ok().map(|sample| sample.key_expr().to_string()));
            }
        }
        let lease_like =
            [format!("s2/sim/jobs/{id}/lease"), format!("s2/sim/jobs/{id}/lease/0123"), format!("s2/sim/jobs/{id}")];
        let _tokens: Vec<_> = seen
            .iter()
            .chain(&lease_like)
            .filter_map(|key| stranger.liveliness().declare_token(key.as_str()).wait().ok())
            .collect();
        let keeping = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
        let keeper = {
            let (keeping, stranger, key) =
                (keeping.clone(), stranger.clone(), s2_proto::zenoh_api::input_key("s2/sim", &id));
            std::thread::spawn(move || {
                for seq in 0.. {
                    if !keeping.load(std::sync::atomic::Ordering::SeqCst) {
                        break;
                    }
                    let message = codec::to_postcard(&s2_proto::live::LiveMessage {
                        seq,
                        step: None,
                        input: s2_proto::live::LiveInput::KeepAlive,
                    });
                    let _ = stranger.put(&key, message).attachment(robot_token.as_str()).wait();
                    std::thread::sleep(std::time::Duration::from_millis(100));
                }
            })
        };
        std::thread::sleep(std::time::Duration::from_millis(1200));
        assert_eq!(owner.status(&id).unwrap().state, JobState::Running, "the owner holds its job past two leases");

        // The owner lets go: the job ends within its lease, whatever the stranger does.
        let released = std::time::Instant::now();
        live_job.release();
        let ended = wait_for(&owner, &id, |s| s.state.is_terminal());
        let took = released.elapsed();
        keeping.store(false, std::sync::atomic::Ordering::SeqCst);
        keeper.join().unwrap();
        println!(
            "{}: the stranger saw the liveliness keys {seen:?}; the job ended {:?} {took:?} after its owner let go",
            if acl { "with access control" } else { "without" },
            ended.reason
        );
        assert_eq!(ended.reason, Some(Reason::LeaseExpired), "{ended:?}");
        assert!(took < std::time::Duration::from_secs(3), "the lease ran out {took:?} after the owner let go");
        assert!(seen.iter().all(|key| !key.contains(&id)), "no key of the API names the job: {seen:?}");
    }
}
