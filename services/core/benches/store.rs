//! Whether the store's one connection makes its readers wait on each other: job-status reads
//! per second from 1, 2 and 4 threads through one store (one connection behind its lock, as the
//! services run) against one store per thread on the same file (what a pool of connections
//! would give), beside the rate the HTTP API asks of the store when clients read statuses as
//! fast as it answers, with the workers running small jobs meanwhile.
//!
//! `cargo bench -p s2-core --bench store`

mod common;

use s2_core::store::Store;
use s2_proto::service::Target;
use s2_proto::{codec, Job};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const JOBS: usize = 1000;
const SPAN: Duration = Duration::from_secs(2);

/// Reads per second of `threads` threads, each reading job statuses (round the `ids`) through
/// `store_of(thread)` for [`SPAN`].
fn reads_per_second(threads: usize, ids: &[String], store_of: impl Fn(usize) -> Arc<Store>) -> f64 {
    let started = Instant::now();
    let reads: usize = std::thread::scope(|scope| {
        let readers: Vec<_> = (0..threads)
            .map(|thread| {
                let store = store_of(thread);
                scope.spawn(move || {
                    let mut reads = 0;
                    while started.elapsed() < SPAN {
                        let id = &ids[(reads * 7 + thread * 13) % ids.len()];
                        assert!(store.status(id).unwrap().is_some());
                        reads += 1;
                    }
                    reads
                })
            })
            .collect();
        readers.into_iter().map(|reader| reader.join().unwrap()).sum()
    });
    reads as f64 / started.elapsed().as_secs_f64()
}

fn main() {
    let folder = std::env::temp_dir().join(format!("s2-bench-store-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&folder);
    std::fs::create_dir_all(&folder).unwrap();
    let path = folder.join("jobs.sqlite");
    let job: Job = codec::job_from_json(include_str!("../../../examples/wta5.json")).unwrap();
    let shared = Arc::new(Store::open(&path).unwrap());
    let ids: Vec<String> = (0..JOBS).map(|n| format!("job-{n:04}")).collect();
    for id in &ids {
        shared.submit(id, "bench", Target::Sim, 0, &job).unwrap();
    }
    let own: Vec<Arc<Store>> = (0..4).map(|_| Arc::new(Store::open(&path).unwrap())).collect();
    let mut one_thread = 0.0;
    for threads in [1, 2, 4] {
        let through_one = reads_per_second(threads, &ids, |_| shared.clone());
        let through_own = reads_per_second(threads, &ids, |thread| own[thread].clone());
        if threads == 1 {
            one_thread = through_one;
        }
        println!(
            "store status reads, {threads} thread(s): {through_one:.0}/s through one connection, {through_own:.0}/s with a connection each (pool gain ×{:.2})",
            through_own / through_one
        );
    }
    drop((shared, own));
    let _ = std::fs::remove_dir_all(&folder);

    // The HTTP API: status reads as fast as it answers them, while small jobs run.
    let bench = common::start("store", 2, Default::default());
    let statuses: Vec<String> = (0..100).map(|_| bench.api.submit(&job).id).collect();
    for threads in [1, 4, 16] {
        let running = AtomicBool::new(true);
        let started = Instant::now();
        let reads: usize = std::thread::scope(|scope| {
            scope.spawn(|| {
                while running.load(Ordering::Relaxed) {
                    bench.api.wait(&bench.api.submit(&job).id);
                }
            });
            let readers: Vec<_> = (0..threads)
                .map(|thread| {
                    let (api, statuses) = (&bench.api, &statuses);
                    scope.spawn(move || {
                        let mut reads = 0;
                        while started.elapsed() < SPAN {
                            api.status(&statuses[(reads + thread) % statuses.len()]);
                            reads += 1;
                        }
                        reads
                    })
                })
                .collect();
            let reads = readers.into_iter().map(|reader| reader.join().unwrap()).sum();
            running.store(false, Ordering::Relaxed);
            reads
        });
        let rate = reads as f64 / started.elapsed().as_secs_f64();
        println!(
            "HTTP GET /v1/jobs/{{id}}, {threads} client(s), small jobs running: {rate:.0}/s, {:.0} % of what one store connection serves alone",
            100.0 * rate / one_thread
        );
    }
}
