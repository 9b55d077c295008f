//! A shared service survives its users: runaway jobs end at their limits with the service's
//! memory bounded, a job that takes the service down is not run for ever, and refusals stay
//! small and precise. The release binaries, over loopback.

use s2_e2e::lab_router::{certificates, token_file, LabRouter};
use s2_e2e::{scratch, start_service, wait_for, Endpoint, Running};
use s2_engine::testgen::always_firing;
use s2_proto::service::{JobState, JobStatus, Reason, Submission, Target};
use s2_proto::{codec, Job, StreamRecord};
use serde_json::json;

fn submit(service: &Endpoint, job: &Job) -> JobStatus {
    let submission = Submission::new(Target::Sim, job.clone());
    let text = service.request("POST", "/v1/jobs").send_string(&codec::to_json(&submission)).unwrap();
    codec::from_json(&text.into_string().unwrap()).unwrap()
}

/// The spikes of a job's stored batches, counted from its spike stream as it comes.
fn stored_spikes(service: &Endpoint, id: &str) -> u64 {
    use std::io::BufRead;
    let stream = service.request("GET", &format!("/v1/jobs/{id}/spikes")).call().unwrap().into_reader();
    std::io::BufReader::new(stream)
        .lines()
        .map(|line| match codec::from_json::<StreamRecord>(&line.unwrap()).unwrap() {
            StreamRecord::Batch(batch) => batch.spikes.len() as u64,
            other => panic!("a spike stream gave {other:?}"),
        })
        .sum()
}

/// The peak resident memory of a running process, in bytes (`VmHWM`).
fn peak_rss(process: &Running) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{}/status", process.0.id())).unwrap();
    let line = status.lines().find(|l| l.starts_with("VmHWM:")).expect("VmHWM in /proc/PID/status");
    line.split_whitespace().nth(1).unwrap().parse::<u64>().unwrap() * 1024
}

/// The memory bound the service keeps under a runaway job.
const RSS_BOUND: u64 = 200 << 20;

#[test]
fn runaway_jobs_end_at_their_spike_limit_with_the_service_under_its_memory_bound() {
    let dir = scratch("hardening_runaway");
    let (process, sim) = start_service("s2-sim", &dir.join("sim"), &[]);
    // 4096 always-firing neurons for 10^7 steps: 4 × 10^10 spikes unless something stops them;
    // in small batches (the store would fill) and in one batch (memory would).
    for batch_steps in [100, 10_000_000] {
        let job = always_firing(4096, 10_000_000, batch_steps, true);
        let submitted = submit(&sim, &job);
        let ended = wait_for(&sim.client(), &submitted.id, |s| s.state.is_terminal());
        assert_eq!((ended.state, ended.reason), (JobState::Failed, Some(Reason::LimitExceeded)), "{ended:?}");
        println!("after the run: peak RSS {} MB", peak_rss(&process) >> 20);
        let message = ended.message.as_deref().unwrap_or_default();
        assert!(message.contains("max_spikes_per_job"), "{message}");
        // The batches before the limit are kept, and no more than the limit.
        let kept = stored_spikes(&sim, &submitted.id);
        assert!(kept <= 5_000_000, "{kept} spikes kept");
        if batch_steps == 100 {
            assert!(kept >= 4_000_000, "the batches before the limit are kept: {kept}");
        }
        let peak = peak_rss(&process);
        println!("batch_steps {batch_steps}: peak RSS {} MB, {kept} spikes kept", peak >> 20);
        assert!(peak < RSS_BOUND, "peak RSS {} MB over {} MB", peak >> 20, RSS_BOUND >> 20);
    }
    // The service still serves.
    let small = always_firing(4, 50, 10, true);
    let done = wait_for(&sim.client(), &submit(&sim, &small).id, |s| s.state.is_terminal());
    assert_eq!(done.state, JobState::Completed, "{done:?}");
}

#[test]
fn a_job_running_through_two_crashes_of_the_service_fails_at_the_third_start_and_the_others_run() {
    let dir = scratch("hardening_crash_loop");
    let data = dir.join("sim");
    // Long enough to be running when the service is killed; nothing recorded.
    let long = always_firing(4096, 10_000_000, 1000, false);
    let (mut process, mut sim) = start_service("s2-sim", &data, &[]);
    let id = submit(&sim, &long).id;
    for crash in 1..=2 {
        wait_for(&sim.client(), &id, |s| s.state == JobState::Running);
        process.0.kill().unwrap();
        process.0.wait().unwrap();
        (process, sim) = start_service("s2-sim", &data, &[]);
        let status = wait_for(&sim.client(), &id, |_| true);
        if crash == 1 {
            assert!(matches!(status.state, JobState::Queued | JobState::Running), "{status:?}");
            assert_eq!(status.attempts, if status.state == JobState::Running { 2 } else { 1 }, "{status:?}");
        } else {
            assert_eq!((status.state, status.reason), (JobState::Failed, Some(Reason::CrashedService)), "{status:?}");
        }
    }
    // The third start serves the others.
    let other = submit(&sim, &always_firing(4, 50, 10, true));
    assert_eq!(wait_for(&sim.client(), &other.id, |s| s.state.is_terminal()).state, JobState::Completed);
    drop(process);
}

#[test]
fn the_systemd_units_keep_what_the_services_write_private_and_sandbox_them() {
    for unit in ["s2-gateway", "s2-sim", "s2-zenoh-router"] {
        let path = s2_e2e::root().join(format!("deploy/systemd/{unit}.service"));
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        for setting in [
            "UMask=0077",
            "NoNewPrivileges=true",
            "ProtectSystem=strict",
            "ProtectHome=true",
            "PrivateTmp=true",
            "PrivateDevices=true",
            "CapabilityBoundingSet=",
        ] {
            assert!(lines.contains(&setting), "{unit}: {setting} missing");
        }
        if text.contains("StateDirectory=") {
            assert!(lines.contains(&"StateDirectoryMode=0700"), "{unit}: StateDirectoryMode=0700 missing");
        }
    }
}

#[test]
fn half_open_connections_are_closed_at_the_header_timeout_or_past_the_cap_for_newcomers() {
    use std::io::Read;
    let dir = scratch("hardening_half_open");
    let config = dir.join("sim.toml");
    std::fs::write(
        &config,
        "http_header_timeout_ms = 500\nhttp_max_connections = 100\nhttp_max_anonymous_per_peer = 100\n",
    )
    .unwrap();
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &["--config", config.to_str().unwrap()]);
    let address = sim.url.trim_start_matches("http://").to_string();
    // 150 connections that never send a byte: 100 are held until the header timeout, the rest
    // closed at once, each for a newer one (the one that has waited longest goes).
    let closing: Vec<_> = (0..150)
        .map(|_| {
            let address = address.clone();
            std::thread::spawn(move || {
                let mut stream = std::net::TcpStream::connect(&address).unwrap();
                let connected = std::time::Instant::now();
                stream.set_read_timeout(Some(std::time::Duration::from_secs(10))).unwrap();
                let mut byte = [0u8; 1];
                // EOF or a reset: the server closed it; a timeout or a byte is a failure.
                let closed = match stream.read(&mut byte) {
                    Ok(n) => n == 0,
                    Err(e) => !matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut),
                };
                closed.then(|| connected.elapsed())
            })
        })
        .collect();
    let after: Vec<std::time::Duration> =
        closing.into_iter().map(|t| t.join().unwrap().expect("a silent connection stayed open")).collect();
    let at_once = after.iter().filter(|t| t.as_millis() < 400).count();
    let at_timeout = after.iter().filter(|t| t.as_millis() >= 450).count();
    assert!(at_once >= 40 && at_timeout >= 90 && at_once + at_timeout == 150, "closed at {after:?}");
    // With the silent ones gone the service answers.
    let answer = ureq::get(&format!("{}/healthz", sim.url)).call().unwrap().into_string().unwrap();
    assert_eq!(answer, "ok\n");
}

/// A small deterministic generator for the corpus (xorshift64*).
struct Random(u64);

impl Random {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// `value` with one random part broken: a field gone, a value of the wrong type or out of
/// range, or an array grown large.
fn break_one(value: &mut serde_json::Value, random: &mut Random) {
    use serde_json::Value;
    let replacements = [
        json!(null),
        json!(-1),
        json!(4_294_967_296u64),
        json!(1e308),
        json!("x"),
        json!([]),
        json!({}),
        json!(true),
        json!(vec![7; 20_000]),
    ];
    let mut at = value;
    loop {
        let children = match at {
            Value::Object(map) if !map.is_empty() => map.len(),
            Value::Array(list) if !list.is_empty() => list.len(),
            _ => 0,
        };
        // Stop here (at random, or at a leaf) and break this part.
        if children == 0 || random.below(3) == 0 {
            match random.below(4) {
                0 => {
                    if let Value::Object(map) = at {
                        let key = map.keys().nth(random.below(map.len().max(1))).cloned();
                        if let Some(key) = key {
                            map.remove(&key);
                            return;
                        }
                    }
                    *at = replacements[random.below(replacements.len())].clone();
                }
                _ => *at = replacements[random.below(replacements.len())].clone(),
            }
            return;
        }
        let k = random.below(children);
        at = match at {
            Value::Object(map) => map.values_mut().nth(k).unwrap(),
            Value::Array(list) => &mut list[k],
            _ => unreachable!(),
        };
    }
}

#[test]
fn a_random_corpus_of_malformed_submissions_and_inputs_gets_small_refusals_and_leaves_the_service_well() {
    use zenoh::Wait;
    let dir = scratch("hardening_corpus");
    let endpoint = format!("tcp/127.0.0.1:{}", s2_e2e::free_port());
    let (process, sim) = start_service("s2-sim", &dir.join("sim"), &["--zenoh-listen", &endpoint]);
    let session =
        zenoh::open(s2_client::session_config(None, &[], std::slice::from_ref(&endpoint)).unwrap()).wait().unwrap();
    let valid: serde_json::Value =
        serde_json::from_str(&format!(r#"{{"target": "sim", "job": {}}}"#, include_str!("../../examples/wta5.json")))
            .unwrap();
    // A live job that waits (its owner never comes within a long lease) takes the inputs.
    let mut live = valid.clone();
    live["live"] = json!({"lease_ms": 60000});
    live["job"]["run"]["steps"] = json!(1_000_000);
    let live = sim.request("POST", "/v1/jobs").send_string(&live.to_string()).unwrap().into_string().unwrap();
    let live_id = serde_json::from_str::<serde_json::Value>(&live).unwrap()["id"].as_str().unwrap().to_string();

    let mut random = Random(0x5eed_1234_abcd_0001);
    let (mut refused, mut accepted, mut largest) = (0, 0, 0);
    let mut check = |status: u16, body: &[u8], what: &str| {
        largest = largest.max(body.len());
        assert!(body.len() <= 64 << 10, "{what}: a {} byte answer", body.len());
        if status < 300 {
            accepted += 1;
        } else {
            refused += 1;
            let refusal: s2_proto::service::ApiError = serde_json::from_slice(body).unwrap_or_else(|e| {
                panic!("{what}: {status} is not an ApiError ({e}): {}", String::from_utf8_lossy(body))
            });
            assert!(!refusal.message.is_empty(), "{what}");
        }
    };
    for case in 0..400 {
        let mut broken = valid.clone();
        for _ in 0..=random.below(3) {
            break_one(&mut broken, &mut random);
        }
        let mut text = broken.to_string().into_bytes();
        if case % 7 == 0 {
            text.truncate(random.below(text.len().max(1)));
        }
        let (path, body) =
            if case % 2 == 0 { ("/v1/jobs".to_string(), text) } else { (format!("/v1/jobs/{live_id}/input"), text) };
        let (status, text) = answer(sim.request("POST", &path), Some(&body));
        if path.ends_with("/input") && status == 202 {
            continue;
        }
        check(status, text.as_bytes(), &format!("case {case} {path}"));
    }
    // Postcard and garbage over zenoh, with the token.
    let valid_postcard = codec::to_postcard(&codec::from_json::<Submission>(&valid.to_string()).unwrap());
    for case in 0..200 {
        let mut payload = valid_postcard.clone();
        match case % 3 {
            0 => payload.truncate(random.below(payload.len())),
            1 => {
                for _ in 0..=random.below(8) {
                    let at = random.below(payload.len());
                    payload[at] = random.next() as u8;
                }
            }
            _ => payload = (0..random.below(4096)).map(|_| random.next() as u8).collect(),
        }
        let replies = session.get("s2/sim/submit").payload(payload).attachment(sim.token.clone()).wait().unwrap();
        let reply = replies.recv_timeout(std::time::Duration::from_secs(10)).unwrap().expect("an answer");
        let bytes = match reply.result() {
            Ok(sample) => sample.payload().to_bytes().into_owned(),
            Err(error) => error.payload().to_bytes().into_owned(),
        };
        assert!(bytes.len() <= 64 << 10, "zenoh case {case}: a {} byte answer", bytes.len());
        match codec::from_postcard::<s2_proto::zenoh_api::Answer>(&bytes).unwrap() {
            s2_proto::zenoh_api::Answer::Job(_) => accepted += 1,
            s2_proto::zenoh_api::Answer::Error(_) => refused += 1,
            other => panic!("zenoh case {case}: {other:?}"),
        }
    }
    println!(
        "{refused} refused, {accepted} accepted, largest HTTP answer {largest} bytes, peak RSS {} MB",
        peak_rss(&process) >> 20
    );
    assert!(refused > 400, "the corpus is mostly malformed: {refused} refused");
    assert!(peak_rss(&process) < RSS_BOUND);
    assert_eq!(ureq::get(&format!("{}/healthz", sim.url)).call().unwrap().into_string().unwrap(), "ok\n");
}

/// (status, body) of a request, whatever its status.
fn answer(request: ureq::Request, body: Option<&[u8]>) -> (u16, String) {
    let outcome = match body {
        Some(body) => request.set("content-type", "application/json").send_bytes(body),
        None => request.call(),
    };
    match outcome {
        Ok(response) | Err(ureq::Error::Status(_, response)) => {
            let status = response.status();
            let mut text = String::new();
            std::io::Read::read_to_string(&mut response.into_reader(), &mut text).unwrap();
            (status, text)
        }
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn refusals_are_small_json_and_name_the_field_and_from_seq_past_the_end_gives_nothing() {
    let dir = scratch("hardening_refusals");
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &[]);
    let refusal = |(status, text): (u16, String)| -> (u16, s2_proto::service::ApiError, usize) {
        let error = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{status} {text}: {e}"));
        (status, error, text.len())
    };
    // A job of 340,000 bad synapses (about 14 MB): the first 100 problems and the count.
    let synapses: Vec<String> =
        (0..340_000).map(|i| format!(r#"{{"pre":0,"post":{},"weight":1,"delay":1}}"#, 1_000_000 + i)).collect();
    let job = format!(
        r#"{{"target":"sim","job":{{"format":1,"network":{{"populations":[{{"name":"p","size":4,"model":"lif"}}],
        "projections":[{{"pre":"p","post":"p","receptor":"exc","connector":{{"list":[{}]}}}}]}},"run":{{"steps":10}}}}}}"#,
        synapses.join(",")
    );
    assert!(job.len() > 13 << 20 && job.len() < 16 << 20, "{} bytes", job.len());
    let (status, error, size) = refusal(answer(sim.request("POST", "/v1/jobs"), Some(job.as_bytes())));
    assert_eq!((status, error.code.as_str()), (400, "invalid_job"));
    assert!(size < 64 << 10, "a {size} byte answer");
    assert!(error.message.ends_with("… and 339900 more problem(s)"), "{}", &error.message[error.message.len() - 80..]);
    assert_eq!(error.field.as_deref(), Some("job.network.projections[0].connector.list[0].post"));

    // Decoding errors name the field; query strings, routes and methods refuse in JSON too.
    let wrong_type = br#"{"target":"sim","job":{"format":1,"network":{"populations":[{"name":"p","size":"four","model":"lif"}]},"run":{"steps":10}}}"#;
    let (status, error, _) = refusal(answer(sim.request("POST", "/v1/jobs"), Some(wrong_type)));
    assert_eq!((status, error.field.as_deref()), (400, Some("job.network.populations[0].size")), "{error:?}");
    let (status, error, _) = refusal(answer(sim.request("GET", "/v1/jobs?state=bogus&owner"), None));
    assert_eq!((status, error.code.as_str()), (400, "bad_request"));
    let (status, error, _) = refusal(answer(sim.request("GET", "/v1/jobs/x/spikes?from_seq=-1"), None));
    assert_eq!((status, error.code.as_str()), (400, "bad_request"));
    let (status, error, _) = refusal(answer(sim.request("GET", "/v1/nowhere"), None));
    assert_eq!((status, error.code.as_str()), (404, "not_found"));
    let (status, error, _) = refusal(answer(sim.request("PATCH", "/v1/jobs"), None));
    assert_eq!((status, error.code.as_str()), (405, "method_not_allowed"));
    // A job id that is not UTF-8 is refused in JSON, naming it, on every route that takes one.
    for path in ["/v1/jobs/%FF", "/v1/jobs/%C3%28/spikes", "/v1/jobs/%FF/result", "/v1/jobs/%FF/trajectory"] {
        let (status, error, _) = refusal(answer(sim.request("GET", path), None));
        assert_eq!((status, error.code.as_str(), error.field.as_deref()), (400, "bad_request", Some("id")), "{path}");
    }
    // A job's name is bounded, and a refusal does not echo a long one.
    let mut named: serde_json::Value =
        serde_json::from_str(&format!(r#"{{"target":"sim","job":{}}}"#, include_str!("../../examples/wta5.json")))
            .unwrap();
    named["job"]["name"] = json!("n".repeat(1 << 20));
    let (status, error, size) = refusal(answer(sim.request("POST", "/v1/jobs"), Some(named.to_string().as_bytes())));
    assert_eq!((status, error.field.as_deref()), (400, Some("job.name")), "{error:?}");
    assert!(size < 1024, "a {size} byte answer");

    // An owner's name is a chunk of zenoh keys: an admin cannot submit for `ada/*`.
    let small = format!(r#"{{"target":"sim","job":{}}}"#, include_str!("../../examples/wta5.json"));
    let mut foreign: serde_json::Value = serde_json::from_str(&small).unwrap();
    foreign["owner"] = json!("ada/*");
    let (status, error, _) = refusal(answer(sim.request("POST", "/v1/jobs"), Some(foreign.to_string().as_bytes())));
    assert_eq!((status, error.code.as_str(), error.field.as_deref()), (400, "bad_request", Some("owner")), "{error:?}");

    // A live job's input is bounded like any body.
    let mut live: serde_json::Value = serde_json::from_str(&small).unwrap();
    live["live"] = json!({"lease_ms": 60000});
    let (_, text) = answer(sim.request("POST", "/v1/jobs"), Some(live.to_string().as_bytes()));
    let live_id = serde_json::from_str::<serde_json::Value>(&text).unwrap()["id"].as_str().unwrap().to_string();
    // Just over the limit: the service reads it all before it answers, so the answer is not lost to
    // a connection reset while the client is still sending.
    let flood = vec![b' '; (1 << 20) + 1];
    let (status, error, _) = refusal(answer(sim.request("POST", &format!("/v1/jobs/{live_id}/input")), Some(&flood)));
    assert_eq!((status, error.code.as_str()), (413, "too_large"));

    // Streams from past the last batch give nothing, never batch 0; past the store's 63 bits
    // of sequence numbers, a refusal naming the field.
    let (_, text) = answer(sim.request("POST", "/v1/jobs"), Some(small.as_bytes()));
    let id = serde_json::from_str::<serde_json::Value>(&text).unwrap()["id"].as_str().unwrap().to_string();
    wait_for(&sim.client(), &id, |s| s.state.is_terminal());
    for from_seq in ["9223372036854775808", "18446744073709551615"] {
        let request = sim.request("GET", &format!("/v1/jobs/{id}/spikes?from_seq={from_seq}"));
        let (status, error, _) = refusal(answer(request, None));
        assert_eq!((status, error.code.as_str(), error.field.as_deref()), (400, "bad_request", Some("from_seq")));
    }
    for from_seq in ["3", "9223372036854775807"] {
        let (status, text) = answer(sim.request("GET", &format!("/v1/jobs/{id}/spikes?from_seq={from_seq}")), None);
        assert_eq!(status, 200);
        let first = text.lines().next().map(|l| codec::from_json::<StreamRecord>(l).unwrap());
        match (from_seq, first) {
            ("3", Some(StreamRecord::Batch(batch))) => assert_eq!(batch.seq, 3),
            ("3", other) => panic!("from_seq 3 gave {other:?}"),
            (_, None) => {}
            (_, Some(record)) => panic!("from_seq {from_seq} gave {record:?}"),
        }
    }
}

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
    let job: Job = codec::job_from_json(include_str!("../../examples/wta5.json")).unwrap();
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
    let job: Job = codec::job_from_json(include_str!("../../examples/wta5.json")).unwrap();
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
fn idle_streams_of_a_finished_thousand_batch_job_hold_little_memory_and_go_with_their_clients() {
    let dir = scratch("hardening_idle_streams");
    let (process, sim) = start_service("s2-sim", &dir.join("sim"), &[]);
    // 1000 batches of 40 neurons × 100 steps: about 4 M spikes (48 MB of batches) in the store.
    let job = always_firing(40, 100_000, 100, true);
    let id = submit(&sim, &job).id;
    let done = wait_for(&sim.client(), &id, |s| s.state.is_terminal());
    assert_eq!((done.state, done.batches), (JobState::Completed, 1000), "{done:?}");
    let rss = |process: &Running| {
        let status = std::fs::read_to_string(format!("/proc/{}/status", process.0.id())).unwrap();
        let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap().to_string();
        line.split_whitespace().nth(1).unwrap().parse::<u64>().unwrap() * 1024
    };
    let before = rss(&process);
    // 20 clients ask for the whole stream and read nothing.
    let address = sim.url.trim_start_matches("http://").to_string();
    let idle: Vec<std::net::TcpStream> = (0..20)
        .map(|_| {
            let mut stream = std::net::TcpStream::connect(&address).unwrap();
            let request =
                format!("GET /v1/jobs/{id}/spikes HTTP/1.1\r\nHost: s2\r\nAuthorization: Bearer {}\r\n\r\n", sim.token);
            std::io::Write::write_all(&mut stream, request.as_bytes()).unwrap();
            stream
        })
        .collect();
    std::thread::sleep(std::time::Duration::from_secs(1));
    let held = rss(&process).saturating_sub(before);
    println!("20 idle streams of a finished 1000-batch job hold {} MB", held >> 20);
    // Before, each held its job's every batch (about 58 MB).
    assert!(held < 100 << 20, "20 idle streams hold {} MB", held >> 20);
    drop(idle);
    std::thread::sleep(std::time::Duration::from_millis(500));
    // The service serves on, and a reading client gets every batch.
    let text = sim.request("GET", &format!("/v1/jobs/{id}/spikes?from_seq=990")).call().unwrap().into_string().unwrap();
    assert_eq!(text.lines().count(), 10);
}

#[test]
fn a_512_mb_zenoh_query_is_dropped_as_it_arrives_and_the_service_stays_small_and_serving() {
    use s2_client::JobService;
    use zenoh::Wait;
    let dir = scratch("hardening_zenoh_huge");
    let endpoint = format!("tcp/127.0.0.1:{}", s2_e2e::free_port());
    let (process, sim) = start_service("s2-sim", &dir.join("sim"), &["--zenoh-listen", &endpoint]);
    let client = s2_client::ZenohClient::connect(std::slice::from_ref(&endpoint), "s2/sim", &sim.token).unwrap();
    let session = zenoh::open(s2_client::session_config(None, &[], &[endpoint]).unwrap()).wait().unwrap();
    // A submission of 512 MB with a valid token: zenoh drops it while reassembling it.
    let started = std::time::Instant::now();
    let replies = session
        .get("s2/sim/submit")
        .payload(vec![0u8; 512 << 20])
        .attachment(sim.token.clone())
        .timeout(std::time::Duration::from_secs(5))
        .wait()
        .unwrap();
    // zenoh ends a query that times out with an error reply of its own.
    let answers = replies.iter().filter(|reply| reply.result().is_ok()).count();
    println!(
        "512 MB query: {answers} answers after {:?}, service peak RSS {} MB",
        started.elapsed(),
        peak_rss(&process) >> 20
    );
    assert_eq!(answers, 0, "the service took a 512 MB message");
    assert!(peak_rss(&process) < RSS_BOUND, "peak RSS {} MB", peak_rss(&process) >> 20);
    // It serves as before.
    let job: Job = codec::job_from_json(include_str!("../../examples/wta5.json")).unwrap();
    let submitted = client.submit(&Submission::new(Target::Sim, job)).unwrap();
    assert_eq!(wait_for(&client, &submitted.id, |s| s.state.is_terminal()).state, JobState::Completed);
}

/// The resident memory of a running process now, in bytes (`VmRSS`), and its peak (`VmHWM`)
/// taken again from now on.
fn rss_now_and_reset_peak(process: &Running) -> u64 {
    let pid = process.0.id();
    std::fs::write(format!("/proc/{pid}/clear_refs"), "5").expect("reset the peak resident memory");
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).expect("VmRSS in /proc/PID/status");
    line.split_whitespace().nth(1).unwrap().parse::<u64>().unwrap() * 1024
}

/// `count` fetches of `path` at once: each answer's length and checksum (FNV-1a).
fn fetch_at_once(service: &Endpoint, path: &str, count: usize) -> Vec<(usize, u64)> {
    use std::io::Read;
    let fetches: Vec<_> = (0..count)
        .map(|_| {
            let request = service.request("GET", path);
            std::thread::spawn(move || {
                let mut reader = request.call().unwrap().into_reader();
                let (mut length, mut hash, mut buffer) = (0, 0xcbf2_9ce4_8422_2325u64, vec![0u8; 1 << 16]);
                loop {
                    let n = reader.read(&mut buffer).unwrap();
                    if n == 0 {
                        return (length, hash);
                    }
                    length += n;
                    for &byte in &buffer[..n] {
                        hash = (hash ^ byte as u64).wrapping_mul(0x100_0000_01b3);
                    }
                }
            })
        })
        .collect();
    fetches.into_iter().map(|f| f.join().unwrap()).collect()
}

#[test]
fn large_results_fetched_at_once_are_answered_from_the_store_in_bounded_memory() {
    let dir = scratch("hardening_large_results");
    let (process, sim) = start_service("s2-sim", &dir.join("sim"), &[]);
    // 4 M recorded spikes (about 160 MB of JSON), each answer a page of batches at a time; and
    // 4096 voltage traces of 2400 steps (a 39 MB record, some 100 MB of JSON), which answers
    // hold whole while they last: no more at once than the answers' budget (256 MiB) holds.
    let spikes = always_firing(4096, 1000, 100, true);
    let mut voltages = always_firing(4096, 2400, 1000, false);
    voltages.network.populations[0].record.voltages = s2_proto::job::VoltageRecord::All;
    // Bounds: a fifth of one whole answer for the eight spike answers together (each of them
    // whole in memory would be 1.7 GB); the answers' budget for the voltages.
    for (job, what, count, bound) in [(spikes, "spikes", 8, 160u64 << 20), (voltages, "voltages", 4, 256 << 20)] {
        let id = submit(&sim, &job).id;
        let done = wait_for(&sim.client(), &id, |s| s.state.is_terminal());
        assert_eq!(done.state, JobState::Completed, "{done:?}");
        let path = format!("/v1/jobs/{id}/result");
        let before = rss_now_and_reset_peak(&process);
        let started = std::time::Instant::now();
        let answers = fetch_at_once(&sim, &path, count);
        let took = started.elapsed();
        let growth = peak_rss(&process).saturating_sub(before);
        println!(
            "{what}: {count} × {} MB answers at once in {took:.1?}; the service from {} MB grew by {} MB",
            answers[0].0 >> 20,
            before >> 20,
            growth >> 20
        );
        assert!(answers.iter().all(|a| *a == answers[0]), "every answer is the same: {answers:?}");
        assert!(growth < bound, "{what}: grew by {} MB", growth >> 20);
        // The answer is the result: as JSON whole, and as NDJSON records.
        let whole: s2_proto::RunResult = codec::from_json(&service_text(&sim, &path, "application/json")).unwrap();
        assert_eq!(whole.summary.total_spikes, 4096 * u64::from(job.run.steps));
        let records = service_text(&sim, &path, "application/x-ndjson");
        let from_records = s2_proto::RunResult::from_records(
            records.lines().map(|l| codec::from_json::<s2_proto::StreamRecord>(l).unwrap()),
        )
        .unwrap();
        assert!(from_records == whole, "NDJSON and JSON give the same result");
    }
}

fn service_text(service: &Endpoint, path: &str, accept: &str) -> String {
    answer(service.request("GET", path).set("accept", accept), None).1
}

#[test]
fn a_retried_submission_with_an_idempotency_key_gets_its_first_job_over_http_and_zenoh() {
    use s2_client::JobService;
    let dir = scratch("hardening_idempotency");
    let endpoint = format!("tcp/127.0.0.1:{}", s2_e2e::free_port());
    let (_sim, sim) = start_service("s2-sim", &dir.join("sim"), &["--zenoh-listen", &endpoint]);
    let small = format!(r#"{{"target":"sim","job":{}}}"#, include_str!("../../examples/wta5.json"));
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
    let job: Job = codec::job_from_json(include_str!("../../examples/wta5.json")).unwrap();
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
        let mut job: Job = codec::job_from_json(include_str!("../../examples/wta5.json")).unwrap();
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
