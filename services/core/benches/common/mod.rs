//! What the service benchmarks share: an in-process CPU-twin service over loopback HTTP.

#![allow(dead_code)] // Each benchmark uses its part.

use s2_core::runner::{Runner, SimRunner};
use s2_core::service::{Service, Settings};
use s2_core::store::Store;
use s2_proto::service::{JobState, JobStatus, Submission, Target};
use s2_proto::{codec, Job};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

/// The service's URL and its bearer header.
pub(crate) struct Api {
    pub(crate) url: String,
    pub(crate) bearer: String,
}

impl Api {
    pub(crate) fn request(&self, method: &str, path: &str) -> ureq::Request {
        ureq::request(method, &format!("{}{path}", self.url)).set("authorization", &self.bearer)
    }

    pub(crate) fn submit(&self, job: &Job) -> JobStatus {
        let submission = Submission { owner: "bench".into(), ..Submission::new(Target::Sim, job.clone()) };
        let text =
            self.request("POST", "/v1/jobs").send_string(&codec::to_json(&submission)).unwrap().into_string().unwrap();
        codec::from_json(&text).unwrap()
    }

    pub(crate) fn status(&self, id: &str) -> JobStatus {
        codec::from_json(&self.request("GET", &format!("/v1/jobs/{id}")).call().unwrap().into_string().unwrap())
            .unwrap()
    }

    /// Poll until job `id` has ended.
    pub(crate) fn wait(&self, id: &str) -> JobStatus {
        loop {
            let status = self.status(id);
            if status.state.is_terminal() {
                return status;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

/// A running in-process service: its runtime, the service, its HTTP API and its data folder.
pub(crate) struct Bench {
    pub(crate) runtime: tokio::runtime::Runtime,
    pub(crate) service: Arc<Service>,
    pub(crate) api: Api,
    pub(crate) data: PathBuf,
    pub(crate) listener_addr: std::net::SocketAddr,
}

/// Start a CPU-twin service `name` with `workers` workers and `settings`, its store in a fresh
/// temporary folder, serving HTTP on a loopback port.
pub(crate) fn start(name: &str, workers: usize, settings: Settings) -> Bench {
    let data = std::env::temp_dir().join(format!("s2-bench-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&data);
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let runners: Vec<(Arc<dyn Runner>, Vec<Target>)> =
        (0..workers).map(|_| (Arc::new(SimRunner) as Arc<dyn Runner>, vec![Target::Sim])).collect();
    let service = Service::with(name, Store::open(&data.join("jobs.sqlite")).unwrap(), runners, settings);
    service.start().unwrap();
    let token = service.auth.local_token().unwrap().to_string();
    let listener = runtime.block_on(tokio::net::TcpListener::bind("127.0.0.1:0")).unwrap();
    let listener_addr = listener.local_addr().unwrap();
    let api = Api { url: format!("http://{listener_addr}"), bearer: format!("Bearer {token}") };
    runtime.spawn(s2_core::program::serve_on(service.clone(), listener, Default::default(), std::future::pending()));
    Bench { runtime, service, api, data, listener_addr }
}

impl Bench {
    /// Bytes of the store's files (database and write-ahead log).
    pub(crate) fn store_bytes(&self) -> u64 {
        ["jobs.sqlite", "jobs.sqlite-wal"]
            .iter()
            .filter_map(|f| std::fs::metadata(self.data.join(f)).ok())
            .map(|m| m.len())
            .sum()
    }

    /// Whether job `id` ran to completion.
    pub(crate) fn completed(&self, id: &str) -> bool {
        self.api.wait(id).state == JobState::Completed
    }
}

impl Drop for Bench {
    fn drop(&mut self) {
        self.service.stop();
        let _ = std::fs::remove_dir_all(&self.data);
    }
}

/// This process's peak resident memory so far, in MB (`VmHWM`).
pub(crate) fn peak_rss_mb() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmHWM:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse::<u64>().unwrap() / 1024
}

/// This process's resident memory now, in MB (`VmRSS`).
pub(crate) fn rss_mb() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse::<u64>().unwrap() / 1024
}
