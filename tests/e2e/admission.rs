//! One caller cannot lock the others out of a service's HTTP API: a user holding every stream
//! and connection it may, a flood of slowly sent request heads, and streams whose clients take
//! nothing each cost only the caller's own share, while another user, the health checks and an
//! admin are served. The release binaries, over loopback, with raw TCP clients.

use s2_e2e::{scratch, sha256_hex, start_service, wait_for, Endpoint};
use s2_engine::testgen::always_firing;
use s2_proto::service::{JobState, JobStatus, Submission, Target};
use std::io::{Read, Write};
use std::net::TcpStream;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A service with users `ada` and `bob` and the admin `root` (tokens: their names with
/// `-secret`), under `config` (TOML lines).
fn lab_service(test: &str, config: &str) -> (s2_e2e::Running, Endpoint) {
    let dir = scratch(test);
    std::fs::create_dir_all(&dir).unwrap();
    let tokens: String = [("ada", "user"), ("bob", "user"), ("root", "admin")]
        .iter()
        .map(|(user, role)| {
            format!("[[token]]\nuser = \"{user}\"\nrole = \"{role}\"\nsha256 = \"{}\"\n\n", sha256_hex(&secret(user)))
        })
        .collect();
    std::fs::write(dir.join("tokens.toml"), tokens).unwrap();
    std::fs::set_permissions(dir.join("tokens.toml"), std::os::unix::fs::PermissionsExt::from_mode(0o600)).unwrap();
    std::fs::write(dir.join("service.toml"), config).unwrap();
    let (tokens, config) = (dir.join("tokens.toml"), dir.join("service.toml"));
    let (process, endpoint) = start_service(
        "s2-sim",
        &dir.join("sim"),
        &["--tokens", tokens.to_str().unwrap(), "--config", config.to_str().unwrap()],
    );
    (process, endpoint.as_token(&secret("bob")))
}

fn secret(user: &str) -> String {
    format!("{user}-secret")
}

fn address(service: &Endpoint) -> String {
    service.url.trim_start_matches("http://").to_string()
}

/// Send `GET path` with `user`'s token on a new connection and read the answer's head: its
/// status, or `None` if the server closed the connection first. The connection stays open.
fn get(service: &Endpoint, path: &str, user: Option<&str>) -> (Option<u16>, TcpStream) {
    let mut stream = TcpStream::connect(address(service)).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let auth = user.map(|u| format!("Authorization: Bearer {}\r\n", secret(u))).unwrap_or_default();
    let status = match write!(stream, "GET {path} HTTP/1.1\r\nHost: s2\r\n{auth}\r\n") {
        Ok(()) => status_line(&stream),
        Err(_) => None,
    };
    (status, stream)
}

/// The status of the answer whose head starts on `stream`, reading its first line a byte at a
/// time: nothing past it is taken from the connection (a stalled stream's client reads nothing).
fn status_line(mut stream: &TcpStream) -> Option<u16> {
    let (mut line, mut byte) = (Vec::new(), [0u8; 1]);
    while stream.read(&mut byte).ok()? == 1 && byte[0] != b'\n' {
        line.push(byte[0]);
    }
    String::from_utf8(line).ok()?.split_whitespace().nth(1)?.parse().ok()
}

/// A whole request with `Connection: close` on a new connection: its status and body.
fn call(service: &Endpoint, path: &str, user: Option<&str>) -> (u16, String) {
    let mut stream = TcpStream::connect(address(service)).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let auth = user.map(|u| format!("Authorization: Bearer {}\r\n", secret(u))).unwrap_or_default();
    write!(stream, "GET {path} HTTP/1.1\r\nHost: s2\r\nConnection: close\r\n{auth}\r\n").unwrap();
    let mut answer = String::new();
    let _ = stream.read_to_string(&mut answer);
    let status = answer.split_whitespace().nth(1).and_then(|s| s.parse().ok()).unwrap_or(0);
    (status, answer.split_once("\r\n\r\n").map(|(_, body)| body.to_string()).unwrap_or_default())
}

#[test]
fn a_user_holding_every_stream_and_connection_it_may_leaves_the_others_served() {
    let (_sim, sim) = lab_service(
        "admission_share",
        "http_max_connections = 120\nhttp_reserved_connections = 10\nhttp_max_connections_per_user = 20\n\
         http_max_streams_per_user = 5\n",
    );
    // ada opens 200 lab event streams, one connection each, and keeps every one it gets.
    let mut held = Vec::new();
    let mut answers = std::collections::BTreeMap::<Option<u16>, usize>::new();
    for _ in 0..200 {
        let (status, stream) = get(&sim, "/v1/lab/events", Some("ada"));
        *answers.entry(status).or_default() += 1;
        held.push(stream);
    }
    println!("ada's 200 streams: {answers:?}");
    assert_eq!(answers.get(&Some(200)), Some(&5), "ada holds her five streams and no more: {answers:?}");
    assert_eq!(answers.get(&Some(429)).copied().unwrap_or(0) + answers.get(&None).copied().unwrap_or(0), 195);
    // Past her 20 connections, each is refused naming the limit and closed.
    let (status, body) = call(&sim, "/v1/jobs", Some("ada"));
    assert_eq!(status, 429, "{body}");
    assert!(body.contains("http_max_connections_per_user"), "{body}");

    // Meanwhile everyone else is served as usual.
    let started = Instant::now();
    for _ in 0..41 {
        assert_eq!(call(&sim, "/v1/jobs", Some("bob")).0, 200);
    }
    println!("bob's 41 requests while ada holds her share: {:?}", started.elapsed());
    for path in ["/v1/lab/events"; 3] {
        assert_eq!(get(&sim, path, Some("bob")).0, Some(200), "bob's own streams");
    }
    assert_eq!(call(&sim, "/healthz", None), (200, "ok\n".to_string()));
    assert_eq!(call(&sim, "/v1/admin", Some("root")).0, 200);
    // Gone, ada's connections free her share.
    drop(held);
    let freed = Instant::now();
    while get(&sim, "/v1/lab/events", Some("ada")).0 != Some(200) {
        assert!(freed.elapsed() < Duration::from_secs(10), "ada's closed streams still count");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn slowly_sent_request_heads_cannot_keep_a_user_out() {
    let (_sim, sim) = lab_service(
        "admission_slow_heads",
        "http_header_timeout_ms = 3000\nhttp_max_connections = 100\nhttp_max_anonymous = 60\n\
         http_max_anonymous_per_peer = 30\n",
    );
    // 150 connections without a token, each sending its head a header line every 200 ms and
    // opened again as soon as it is closed.
    let stop = Arc::new(AtomicBool::new(false));
    let opened = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let slow: Vec<_> = (0..150)
        .map(|_| {
            let (stop, opened, address) = (stop.clone(), opened.clone(), address(&sim));
            std::thread::spawn(move || {
                while !stop.load(Ordering::SeqCst) {
                    let Ok(mut stream) = TcpStream::connect(&address) else { continue };
                    opened.fetch_add(1, Ordering::SeqCst);
                    let mut line = "GET /v1/jobs HTTP/1.1\r\n".to_string();
                    while !stop.load(Ordering::SeqCst) && stream.write_all(line.as_bytes()).is_ok() {
                        line = "X-Slow: yes\r\n".into();
                        std::thread::sleep(Duration::from_millis(200));
                    }
                }
            })
        })
        .collect();
    std::thread::sleep(Duration::from_millis(1000));
    let served = (0..41).filter(|_| call(&sim, "/v1/jobs", Some("bob")).0 == 200).count();
    let health = (0..10).filter(|_| call(&sim, "/healthz", None).0 == 200).count();
    stop.store(true, Ordering::SeqCst);
    for thread in slow {
        thread.join().unwrap();
    }
    println!(
        "{} slow connections opened; bob served {served} of 41, health checks {health} of 10",
        opened.load(Ordering::SeqCst)
    );
    assert_eq!((served, health), (41, 10));
}

#[test]
fn a_stream_whose_client_takes_nothing_ends_and_frees_its_place() {
    let (_sim, sim) = lab_service("admission_stalled", "http_max_streams_per_user = 2\nhttp_stream_stall_ms = 1000\n");
    // About 80 MB of spike batches in JSON: far more than loopback's socket buffers hold.
    let job = always_firing(4096, 500, 100, true);
    let text =
        sim.request("POST", "/v1/jobs").send_string(&s2_proto::codec::to_json(&Submission::new(Target::Sim, job)));
    let submitted: JobStatus = s2_proto::codec::from_json(&text.unwrap().into_string().unwrap()).unwrap();
    let done = wait_for(&sim.client(), &submitted.id, |s| s.state.is_terminal());
    assert_eq!(done.state, JobState::Completed, "{done:?}");
    let spikes = format!("/v1/jobs/{}/spikes", submitted.id);
    // Two streams that read nothing past their status line: the third is refused.
    let stalled: Vec<TcpStream> = (0..2)
        .map(|_| {
            let (status, stream) = get(&sim, &spikes, Some("bob"));
            assert_eq!(status, Some(200));
            stream
        })
        .collect();
    let (status, body) = call(&sim, &spikes, Some("bob"));
    assert_eq!(status, 429, "{body}");
    assert!(body.contains("http_max_streams_per_user"), "{body}");
    // Past the stall timeout their connections are closed, and a new stream is served whole.
    std::thread::sleep(Duration::from_millis(2500));
    let (status, body) = call(&sim, &spikes, Some("bob"));
    assert_eq!(status, 200, "the stalled streams still count");
    assert_eq!(body.matches(r#""type":"batch""#).count(), 5, "the stream a client reads is whole");
    for mut stream in stalled {
        stream.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let mut rest = Vec::new();
        assert!(stream.read_to_end(&mut rest).is_ok(), "the server closed the stalled connection");
    }
}

/// POST `body` to `path` as `user` on a new connection: the status and the body of the answer.
fn post(service: &Endpoint, path: &str, user: &str, body: &str) -> (u16, String) {
    let request =
        ureq::post(&format!("{}{path}", service.url)).set("authorization", &format!("Bearer {}", secret(user)));
    match request.send_string(body) {
        Ok(answer) => (answer.status(), answer.into_string().unwrap_or_default()),
        Err(ureq::Error::Status(status, answer)) => (status, answer.into_string().unwrap_or_default()),
        Err(error) => panic!("POST {path}: {error}"),
    }
}

/// The resident memory of a running process, in bytes (`VmRSS`).
fn rss(process: &s2_e2e::Running) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{}/status", process.0.id())).unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).expect("VmRSS in /proc/PID/status");
    line.split_whitespace().nth(1).unwrap().parse::<u64>().unwrap() * 1024
}

#[test]
fn one_users_costly_designs_do_not_hold_up_anothers_and_their_memory_goes_back() {
    let (process, sim) = lab_service("admission_designs", "");
    // A design near the cost the service takes: a shape fitted by 45 copies of 101,000 steps.
    let costly = r#"{"seqgen": {"nodes": 16, "t_isi": 10, "steps": 101000}, "shape": "circle"}"#;
    let small = r#"{"seqgen": {"nodes": 16, "t_isi": 10, "steps": 2000}}"#;
    let before = rss(&process);
    let ada: Vec<_> = (0..8)
        .map(|_| {
            let sim = sim.clone();
            std::thread::spawn(move || post(&sim, "/v1/seqgen", "ada", costly))
        })
        .collect();
    std::thread::sleep(Duration::from_millis(50));
    let started = Instant::now();
    let (status, body) = post(&sim, "/v1/seqgen", "bob", small);
    let bob_waited = started.elapsed();
    assert_eq!(status, 200, "{body}");
    let answers: Vec<(u16, String)> = ada.into_iter().map(|t| t.join().unwrap()).collect();
    let designed = answers.iter().filter(|(status, _)| *status == 200).count();
    let refused: Vec<_> = answers.iter().filter(|(status, _)| *status == 429).collect();
    println!(
        "bob's design answered in {bob_waited:?} behind ada's; ada: {designed} designed, {} refused",
        refused.len()
    );
    // One at a time: those that came while one ran were refused (a thread the machine started
    // only after the first design ended may have had its turn).
    assert!(designed >= 1 && refused.len() >= 4 && designed + refused.len() == 8, "{answers:?}");
    assert!(refused.iter().all(|(_, body)| body.contains("max_designs_per_user")), "{refused:?}");
    assert!(bob_waited < Duration::from_secs(20), "bob waited {bob_waited:?}");
    // Idle again, the service gives back what the designs used.
    let after = rss(&process);
    println!("resident memory: {} MB before the designs, {} MB after", before >> 20, after >> 20);
    assert!(after < before + (100 << 20), "{} MB before, {} MB after", before >> 20, after >> 20);
}
