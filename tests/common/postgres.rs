//! A PostgreSQL server of a test's own: `initdb` into a temporary directory, `postgres` on a free
//! loopback port (no unix socket but in that directory), a database per store a test asks for.
//! It stops, and its directory goes, when dropped; it is killed with the test if the test dies
//! first. Run as root, the server runs as the `postgres` user (PostgreSQL refuses root).

use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// A running PostgreSQL server.
pub struct TestPostgres {
    server: Child,
    dir: PathBuf,
    port: u16,
    databases: AtomicU32,
    user: Option<(u32, u32)>,
}

/// A PostgreSQL program, from Debian's versioned folder (the newest) or the `PATH`.
fn program(name: &str) -> PathBuf {
    let mut versions: Vec<(u32, PathBuf)> = std::fs::read_dir("/usr/lib/postgresql")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|entry| Some((entry.file_name().to_str()?.parse().ok()?, entry.path().join("bin").join(name))))
        .filter(|(_, path)| path.exists())
        .collect();
    versions.sort();
    if let Some((_, path)) = versions.pop() {
        return path;
    }
    let on_path = std::env::var_os("PATH")
        .and_then(|paths| std::env::split_paths(&paths).map(|dir| dir.join(name)).find(|p| p.exists()));
    on_path.unwrap_or_else(|| {
        panic!("PostgreSQL's {name} is missing: run tests/require-postgres.sh (the Debian package postgresql)")
    })
}

/// The user and group the server runs as when the tests run as root: `postgres` (or `nobody`).
fn server_user() -> Option<(u32, u32)> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        return None;
    }
    let passwd = std::fs::read_to_string("/etc/passwd").expect("read /etc/passwd");
    let entry = |name: &str| {
        passwd.lines().find_map(|line| {
            let fields: Vec<&str> = line.split(':').collect();
            match fields[..] {
                [user, _, uid, gid, ..] if user == name => Some((uid.parse().ok()?, gid.parse().ok()?)),
                _ => None,
            }
        })
    };
    Some(entry("postgres").or_else(|| entry("nobody")).expect("a postgres or nobody user to run PostgreSQL as"))
}

/// `command` run as the server's user, when there is one to switch to.
fn as_server(command: &mut Command, user: Option<(u32, u32)>) -> &mut Command {
    if let Some((uid, gid)) = user {
        command.uid(uid).gid(gid);
    }
    command
}

impl TestPostgres {
    /// Make a cluster and start its server; panics with PostgreSQL's own words if it cannot.
    pub fn start() -> TestPostgres {
        static SERVERS: AtomicU32 = AtomicU32::new(0);
        let dir = std::env::temp_dir().join(format!(
            "s2-postgres-{}-{}",
            std::process::id(),
            SERVERS.fetch_add(1, Ordering::SeqCst)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("make the server's directory");
        let user = server_user();
        if let Some((uid, gid)) = user {
            std::os::unix::fs::chown(&dir, Some(uid), Some(gid)).expect("give the directory to the server's user");
        }
        let data = dir.join("data");
        let mut initdb = Command::new(program("initdb"));
        initdb.arg("-D").arg(&data).args(["-U", "s2", "-A", "trust", "-E", "UTF8", "--no-locale", "--no-sync"]);
        let made = crate::run(as_server(&mut initdb, user));
        assert!(made.status.success(), "initdb failed: {}", String::from_utf8_lossy(&made.stderr));
        for _ in 0..5 {
            let port = crate::free_port();
            let log = dir.join(format!("server-{port}.log"));
            let log_file = std::fs::File::create(&log).expect("make the server's log");
            if let Some((uid, gid)) = user {
                std::os::unix::fs::chown(&log, Some(uid), Some(gid)).expect("give the log to the server's user");
            }
            let mut postgres = Command::new(program("postgres"));
            postgres
                .arg("-D")
                .arg(&data)
                .args(["-p", &port.to_string(), "-c", "listen_addresses=127.0.0.1"])
                .arg("-c")
                .arg(format!("unix_socket_directories={}", dir.display()))
                // A test's data need not outlive a power cut.
                .args(["-c", "fsync=off", "-c", "synchronous_commit=off", "-c", "full_page_writes=off"])
                .stdin(Stdio::null())
                .stdout(log_file.try_clone().unwrap())
                .stderr(log_file);
            as_server(&mut postgres, user);
            // SAFETY: prctl is async-signal-safe; the server dies with the test's thread.
            unsafe {
                postgres.pre_exec(|| {
                    libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                    Ok(())
                });
            }
            let server = postgres.spawn().expect("start postgres");
            let mut running = TestPostgres { server, dir: dir.clone(), port, databases: AtomicU32::new(0), user };
            let started = Instant::now();
            loop {
                let text = std::fs::read_to_string(&log).unwrap_or_default();
                if text.contains("ready to accept connections") {
                    return running;
                }
                if running.server.try_wait().unwrap().is_some() {
                    if text.contains("could not bind") || text.contains("Address already in use") {
                        break;
                    }
                    panic!("postgres stopped: {text}");
                }
                assert!(started.elapsed() < Duration::from_secs(60), "postgres not ready in a minute: {text}");
                std::thread::sleep(Duration::from_millis(20));
            }
            // The port was taken meanwhile: another one. Dropping would remove the cluster.
            std::mem::forget(running);
        }
        panic!("postgres found no free port in five tries");
    }

    /// The address of a new, empty database of this server.
    pub fn new_database(&self) -> String {
        let name = format!("store{}", self.databases.fetch_add(1, Ordering::SeqCst));
        let mut createdb = Command::new(program("createdb"));
        createdb.args(["-h", "127.0.0.1", "-p", &self.port.to_string(), "-U", "s2", &name]);
        let made = crate::run(as_server(&mut createdb, self.user));
        assert!(made.status.success(), "createdb failed: {}", String::from_utf8_lossy(&made.stderr));
        self.url(&name)
    }

    /// The address of database `name` of this server.
    pub fn url(&self, name: &str) -> String {
        format!("postgresql://s2@127.0.0.1:{}/{name}", self.port)
    }
}

impl Drop for TestPostgres {
    fn drop(&mut self) {
        // A fast shutdown (SIGINT), then SIGKILL if it takes over ten seconds.
        // SAFETY: signalling our own child.
        unsafe { libc::kill(self.server.id() as libc::pid_t, libc::SIGINT) };
        let asked = Instant::now();
        while self.server.try_wait().ok().flatten().is_none() {
            if asked.elapsed() > Duration::from_secs(10) {
                let _ = self.server.kill();
                let _ = self.server.wait();
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
