//! Helpers for end-to-end tests: find the workspace's binaries and run them with a time limit.

pub mod lab_router;
pub mod postgres;
pub mod webdriver;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ sits in the workspace").to_path_buf()
}

/// Path of a workspace binary built in the same profile as this test.
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let profile_dir = exe.parent().and_then(Path::parent).expect("target/<profile>/deps/<test>");
    let path = profile_dir.join(name);
    assert!(
        path.exists(),
        "{} is missing: build the binaries first with the same profile (see the README's test command)",
        path.display()
    );
    path
}

/// A fresh scratch directory under the target directory, removed and recreated.
pub fn scratch(test: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe.parent().unwrap().join("e2e-scratch").join(test);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

/// Run a command to completion with stdin from `input`, killing it after `limit`.
pub fn run_with_input(command: &mut Command, input: Option<&[u8]>, limit: Duration) -> Output {
    use std::io::Write;
    let mut child = command
        .stdin(if input.is_some() { Stdio::piped() } else { Stdio::null() })
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start binary");
    if let Some(input) = input {
        child.stdin.take().unwrap().write_all(input).expect("write stdin");
    }
    let started = Instant::now();
    loop {
        if child.try_wait().expect("poll child").is_some() {
            return child.wait_with_output().expect("collect output");
        }
        if started.elapsed() > limit {
            let _ = child.kill();
            let output = child.wait_with_output().expect("collect output");
            panic!("{command:?} ran over {limit:?}; stderr: {}", String::from_utf8_lossy(&output.stderr));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Run a command to completion with no stdin, killing it after a minute.
pub fn run(command: &mut Command) -> Output {
    run_with_input(command, None, Duration::from_secs(60))
}

/// A child process that is killed when dropped, so a failing test leaves nothing running.
pub struct Running(pub std::process::Child);

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Start `command` with its standard output piped: the running process and the first line it
/// prints (where it listens), once printed.
pub fn start_and_read_first_line(command: &mut Command, what: &str) -> (Running, String) {
    use std::io::BufRead;
    let mut child = command.stdout(Stdio::piped()).spawn().unwrap_or_else(|e| panic!("start {what}: {e}"));
    let stdout = child.stdout.take().unwrap();
    let running = Running(child);
    let mut line = String::new();
    std::io::BufReader::new(stdout).read_line(&mut line).unwrap_or_else(|e| panic!("{what}'s first line: {e}"));
    (running, line)
}

/// Start the emulated board on a free loopback port; returns it and its address.
pub fn start_board_emulator(extra: &[&str]) -> (Running, String) {
    let mut command = Command::new(binary("s2-board-emu"));
    command.args(["--listen", "127.0.0.1:0"]).args(extra).stderr(Stdio::inherit());
    let (running, line) = start_and_read_first_line(&mut command, "s2-board-emu");
    let addr = line.trim().rsplit("udp/").next().expect("address line").to_string();
    (running, addr)
}

/// A running service's URL and the token to reach it with (the local admin token it made, or
/// the one a test hands out).
#[derive(Clone)]
pub struct Endpoint {
    /// Base URL of the service, e.g. `http://127.0.0.1:PORT`.
    pub url: String,
    /// Bearer token the requests carry.
    pub token: String,
}

impl std::fmt::Display for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(&self.url)
    }
}

impl Endpoint {
    /// The same service reached with another token.
    pub fn as_token(&self, token: &str) -> Endpoint {
        Endpoint { url: self.url.clone(), token: token.into() }
    }

    /// An HTTP client of the service with this endpoint's token.
    pub fn client(&self) -> s2_client::HttpClient {
        s2_client::HttpClient::new(&self.url).with_token(&self.token)
    }

    /// A request to `path` with this endpoint's bearer token.
    pub fn request(&self, method: &str, path: &str) -> ureq::Request {
        ureq::request(method, &format!("{}{path}", self.url)).set("authorization", &format!("Bearer {}", self.token))
    }
}

/// Start a service binary (`s2-gateway` or `s2-sim`) on a free loopback port with its job store
/// in `data`; returns it and its endpoint once it listens. Without `--tokens` the token is the
/// local admin token the service keeps in `data/local-token`.
pub fn start_service(binary_name: &str, data: &Path, extra: &[&str]) -> (Running, Endpoint) {
    // Tests that do not ask for zenoh get none, so that parallel services never share a port.
    let asks_for_zenoh = extra.iter().any(|a| a.starts_with("--zenoh-"));
    let zenoh: &[&str] = if asks_for_zenoh { &[] } else { &["--no-zenoh"] };
    let mut command = Command::new(binary(binary_name));
    command
        .args(["--listen", "127.0.0.1:0", "--data"])
        .arg(data)
        .args(zenoh)
        .args(extra)
        .env("RUST_LOG", "warn")
        .stderr(Stdio::inherit());
    let (running, line) = start_and_read_first_line(&mut command, binary_name);
    let url = line.trim().rsplit("listening on ").next().expect("listen line").to_string();
    assert!(url.starts_with("http://"), "unexpected first line {line:?}");
    let token = std::fs::read_to_string(data.join("local-token")).unwrap_or_default().trim().to_string();
    (running, Endpoint { url, token })
}

/// SHA-256 hex (as a tokens file names a token), computed by `sha256sum` so that the tests do
/// not share the service's code.
pub fn sha256_hex(token: &str) -> String {
    use std::io::Write;
    let mut child = Command::new("sha256sum").stdin(Stdio::piped()).stdout(Stdio::piped()).spawn().expect("sha256sum");
    child.stdin.take().unwrap().write_all(token.as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    String::from_utf8(out.stdout).unwrap().split_whitespace().next().unwrap().to_string()
}

/// A loopback TCP port that was free a moment ago (for services that cannot bind port 0). It is
/// taken below the kernel's ephemeral range, where no connection's own port lands, and never
/// twice in one process: the tests of the binary run side by side, and a port handed out by
/// binding port 0 could be a connection's a moment later.
pub fn free_port() -> u16 {
    use std::sync::atomic::{AtomicU32, Ordering};
    /// Ports below the ephemeral range handed out to one process at most.
    const SPAN: u32 = 8_000;
    static NEXT: AtomicU32 = AtomicU32::new(0);
    // Linux's default range starts at 32768; the machine's own range, where it says.
    let ephemeral: u32 = std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range")
        .ok()
        .and_then(|text| text.split_whitespace().next()?.parse().ok())
        .unwrap_or(32_768);
    let first = ephemeral.saturating_sub(SPAN).max(1024);
    // Processes side by side (several test binaries) start at different places.
    let start = std::process::id() % SPAN;
    loop {
        let k = NEXT.fetch_add(1, Ordering::Relaxed);
        assert!(k < SPAN, "every port below the ephemeral range was handed out");
        let port = (first + (start + k) % SPAN) as u16;
        if std::net::TcpListener::bind(("127.0.0.1", port)).is_ok() {
            return port;
        }
    }
}

/// Poll a job's status until `done` holds (at most a minute).
pub fn wait_for(
    client: &dyn s2_client::JobService,
    id: &str,
    done: impl Fn(&s2_proto::service::JobStatus) -> bool,
) -> s2_proto::service::JobStatus {
    let started = std::time::Instant::now();
    loop {
        let status = client.status(id).unwrap();
        if done(&status) {
            return status;
        }
        assert!(started.elapsed() < Duration::from_secs(60), "job {id} stuck in {:?}", status.state);
        std::thread::sleep(Duration::from_millis(20));
    }
}
