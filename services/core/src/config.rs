//! Service configuration: a TOML file (examples in `deploy/`), overridden by command-line flags.
//! Every field is optional; what neither gives takes the built-in default, which works with no
//! configuration at all.

use crate::quota::Quotas;
use serde::Deserialize;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

/// How long ended jobs are kept when the configuration does not say.
pub const DEFAULT_RETENTION: std::time::Duration = std::time::Duration::from_secs(7 * 24 * 3600);

/// A service's configuration, from its TOML file and flags; what neither sets takes the built-in
/// default.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// HTTP address.
    pub listen: Option<SocketAddr>,
    /// Directory of the job store (and the local token).
    pub data: Option<PathBuf>,
    /// The service's name in the lab, unique among the services sharing its job store (default:
    /// the program's name, `s2-gateway` or `s2-sim`).
    pub name: Option<String>,
    /// The lab's PostgreSQL job store (`postgresql://user@host:port/database`, or
    /// `host=/run/postgresql dbname=s2`); absent: an SQLite file in `data`.
    pub store: Option<String>,
    /// Gateway: the board's transceiver address; absent means an emulated board in-process.
    pub board: Option<SocketAddr>,
    /// Gateway: the board's kind by name (default `"1"`; see [`BoardKind::listed`]): the
    /// emulated board started in-process is of this kind, and a board at `board` must be.
    ///
    /// [`BoardKind::listed`]: s2_board::board::BoardKind::listed
    pub board_chips: Option<s2_board::board::BoardKind>,
    /// Gateway: store all source spikes on the chip.
    pub stored_stimulus: Option<bool>,
    /// Gateway: tick period in microseconds; absent means free-running.
    pub tick_us: Option<u64>,
    /// Gateway: MiB the board's image cache may hold (recent networks' mappings and what the
    /// board's SRAM holds; default 64, 0 turns it off).
    pub board_cache_mib: Option<u64>,
    /// Gateway: run queued batch jobs that fit the chip together in one chip run (default true).
    pub board_packing: Option<bool>,
    /// Simulation service: jobs run at once.
    pub workers: Option<usize>,
    /// Gateway: how far back board time counts for fair share, in seconds (default 3600).
    pub fair_share_window_s: Option<u64>,
    /// Per-owner quotas (absent: unlimited), at the top level of the file.
    #[serde(flatten)]
    pub quotas: Quotas,
    /// Tokens file (see `deploy/tokens.example.toml`); without one the service makes a local
    /// admin token and listens on loopback only.
    pub tokens: Option<PathBuf>,
    /// Gateway: board faults in a row that quarantine the board (default 3).
    pub quarantine_after: Option<u32>,
    /// Longest wall time of a live job, in seconds (absent: no limit but its step count).
    pub max_live_s: Option<u64>,
    /// Whether a session's run under way at the session's time limit is cancelled (default
    /// false: it completes, then the session closes).
    pub session_limit_cancels_run: Option<bool>,
    /// zenoh endpoints to listen on, e.g. `["tcp/127.0.0.1:7447"]`; `[]` turns zenoh off.
    pub zenoh_listen: Option<Vec<String>>,
    /// zenoh endpoints to connect to (a router, other peers).
    pub zenoh_connect: Option<Vec<String>>,
    /// Prefix of the service's zenoh key expressions, e.g. `s2/gateway`.
    pub zenoh_prefix: Option<String>,
    /// A zenoh json5 configuration (TLS and mTLS certificates, access control) the session
    /// starts from; `zenoh_listen`/`zenoh_connect` replace its endpoints when set.
    pub zenoh_config: Option<PathBuf>,
    /// Longest wait for an HTTP request's head, in milliseconds (default 10000).
    pub http_header_timeout_ms: Option<u64>,
    /// HTTP connections open at once, in all (default 1024).
    pub http_max_connections: Option<usize>,
    /// Of those, the connections users may not take: kept for admins and health checks
    /// (default 64).
    pub http_reserved_connections: Option<usize>,
    /// HTTP connections open at once on which no request was authenticated yet (slowly sent
    /// heads, health checks, the web interface's files; default 256). When full, the one that
    /// has waited longest for a request head is closed for a new one.
    pub http_max_anonymous: Option<usize>,
    /// The same from one peer address (default 64).
    pub http_max_anonymous_per_peer: Option<usize>,
    /// HTTP connections one user holds at once (default 64; admins: no cap).
    pub http_max_connections_per_user: Option<usize>,
    /// Streams (spikes, lab events) one user holds open at once (default 16; admins: no cap).
    pub http_max_streams_per_user: Option<usize>,
    /// A connection whose client takes nothing of what it is sent for this many milliseconds is
    /// broken off, with its answer or stream (default 60000).
    pub http_stream_stall_ms: Option<u64>,
    /// Days an ended job (its result and spikes) is kept unless pinned (default 7; 0: until its
    /// owner's `max_store_bytes_per_user` needs the room).
    pub retention_days: Option<u64>,
}

/// Why a TOML file of the service (its configuration, its tokens) could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum TomlFileError {
    /// The file could not be read.
    #[error("reading {path}: {error}")]
    Read {
        /// The file, as given.
        path: String,
        /// The I/O error.
        error: std::io::Error,
    },
    /// The file is not valid TOML or has keys its reader does not know.
    #[error("{path}: {error}")]
    Parse {
        /// The file, as given.
        path: String,
        /// The TOML error, with its line and column.
        error: toml::de::Error,
    },
}

/// The TOML file at `path`, read as a `T`.
pub fn read_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, TomlFileError> {
    let shown = || path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|error| TomlFileError::Read { path: shown(), error })?;
    toml::from_str(&text).map_err(|error| TomlFileError::Parse { path: shown(), error })
}

impl Config {
    /// Where the zenoh session listens and connects. Unless told, a service listens on
    /// `default_listen` — but not when it connects somewhere (a router): then it listens nowhere.
    pub fn zenoh_endpoints(&self, default_listen: &str) -> (Vec<String>, Vec<String>) {
        let connect = self.zenoh_connect.clone().unwrap_or_default();
        let listen = self.zenoh_listen.clone().unwrap_or_else(|| {
            if connect.is_empty() {
                vec![default_listen.to_string()]
            } else {
                Vec::new()
            }
        });
        (listen, connect)
    }

    /// The longest a live job may run.
    pub fn max_live(&self) -> Option<std::time::Duration> {
        self.max_live_s.map(std::time::Duration::from_secs)
    }

    /// How long ended jobs are kept.
    pub fn retention(&self) -> Option<std::time::Duration> {
        match self.retention_days {
            None => Some(DEFAULT_RETENTION),
            Some(0) => None,
            Some(days) => Some(std::time::Duration::from_secs(days * 24 * 3600)),
        }
    }

    /// Read the configuration file at `path`, with no flags applied.
    pub fn load(path: &Path) -> Result<Config, TomlFileError> {
        read_toml(path)
    }

    /// The file at `path` (if any) with the fields that `flags` sets replaced.
    pub fn resolve(path: Option<&Path>, flags: Config) -> Result<Config, TomlFileError> {
        let file = match path {
            Some(path) => Config::load(path)?,
            None => Config::default(),
        };
        Ok(file.overridden_by(flags))
    }

    /// `self` with every field that `flags` sets replaced.
    pub fn overridden_by(self, flags: Config) -> Config {
        Config {
            listen: flags.listen.or(self.listen),
            data: flags.data.or(self.data),
            store: flags.store.or(self.store),
            name: flags.name.or(self.name),
            board: flags.board.or(self.board),
            board_chips: flags.board_chips.or(self.board_chips),
            stored_stimulus: flags.stored_stimulus.or(self.stored_stimulus),
            tick_us: flags.tick_us.or(self.tick_us),
            board_cache_mib: flags.board_cache_mib.or(self.board_cache_mib),
            board_packing: flags.board_packing.or(self.board_packing),
            workers: flags.workers.or(self.workers),
            fair_share_window_s: flags.fair_share_window_s.or(self.fair_share_window_s),
            quotas: flags.quotas.over(&self.quotas),
            tokens: flags.tokens.or(self.tokens),
            quarantine_after: flags.quarantine_after.or(self.quarantine_after),
            max_live_s: flags.max_live_s.or(self.max_live_s),
            session_limit_cancels_run: flags.session_limit_cancels_run.or(self.session_limit_cancels_run),
            zenoh_listen: flags.zenoh_listen.or(self.zenoh_listen),
            zenoh_connect: flags.zenoh_connect.or(self.zenoh_connect),
            zenoh_prefix: flags.zenoh_prefix.or(self.zenoh_prefix),
            zenoh_config: flags.zenoh_config.or(self.zenoh_config),
            http_header_timeout_ms: flags.http_header_timeout_ms.or(self.http_header_timeout_ms),
            http_max_connections: flags.http_max_connections.or(self.http_max_connections),
            http_reserved_connections: flags.http_reserved_connections.or(self.http_reserved_connections),
            http_max_anonymous: flags.http_max_anonymous.or(self.http_max_anonymous),
            http_max_anonymous_per_peer: flags.http_max_anonymous_per_peer.or(self.http_max_anonymous_per_peer),
            http_max_connections_per_user: flags.http_max_connections_per_user.or(self.http_max_connections_per_user),
            http_max_streams_per_user: flags.http_max_streams_per_user.or(self.http_max_streams_per_user),
            http_stream_stall_ms: flags.http_stream_stall_ms.or(self.http_stream_stall_ms),
            retention_days: flags.retention_days.or(self.retention_days),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_override_the_file_and_unknown_keys_are_refused() {
        let file: Config =
            toml::from_str("listen = \"127.0.0.1:9000\"\ndata = \"/var/lib/s2\"\ntick_us = 1000\n").unwrap();
        let flags = Config { listen: Some("127.0.0.1:9100".parse().unwrap()), ..Config::default() };
        let merged = file.overridden_by(flags);
        assert_eq!(merged.listen, Some("127.0.0.1:9100".parse().unwrap()));
        assert_eq!(merged.data.as_deref(), Some(Path::new("/var/lib/s2")));
        assert_eq!(merged.tick_us, Some(1000));
        let error = toml::from_str::<Config>("lisen = \"x\"").unwrap_err().to_string();
        assert!(error.contains("unknown field `lisen`"), "{error}");
    }

    #[test]
    fn the_deploy_examples_parse_and_a_router_connection_listens_nowhere() {
        let gateway: Config = toml::from_str(include_str!("../../../deploy/gateway.toml")).unwrap();
        assert_eq!(gateway.quarantine_after, Some(3));
        // The commented keys are real keys: uncommented, the file still parses.
        let uncommented: String = include_str!("../../../deploy/gateway.toml")
            .lines()
            .map(|line| match line.strip_prefix("# ") {
                Some(setting) if setting.split_once(" = ").is_some_and(|(key, _)| !key.contains(' ')) => setting,
                _ => line,
            })
            .map(|line| format!("{line}\n"))
            .collect();
        let all: Config = toml::from_str(&uncommented).unwrap_or_else(|e| panic!("{e}\n{uncommented}"));
        assert_eq!((all.retention_days, all.http_max_connections), (Some(7), Some(1024)));
        assert_eq!(all.quotas.max_spikes_per_job, Some(5_000_000));
        let sim: Config = toml::from_str(include_str!("../../../deploy/sim.toml")).unwrap();
        assert_eq!(sim.zenoh_prefix.as_deref(), Some("s2/sim"));
        let via_router = Config { zenoh_connect: Some(vec!["tcp/127.0.0.1:7447".into()]), ..Config::default() };
        assert_eq!(via_router.zenoh_endpoints("tcp/127.0.0.1:7448").0, Vec::<String>::new());
        assert_eq!(Config::default().zenoh_endpoints("tcp/127.0.0.1:7448").0, ["tcp/127.0.0.1:7448"]);
    }

    #[test]
    fn the_lab_examples_parse_with_their_names_and_shared_store() {
        for (file, text) in [
            ("board-1", include_str!("../../../deploy/lab/board-1.toml")),
            ("board-2", include_str!("../../../deploy/lab/board-2.toml")),
            ("sim-1", include_str!("../../../deploy/lab/sim-1.toml")),
        ] {
            let config: Config = toml::from_str(text).unwrap_or_else(|e| panic!("{file}: {e}"));
            assert_eq!(config.name.as_deref(), Some(file));
            assert_eq!(config.store.as_deref(), Some("host=/run/postgresql user=s2gate dbname=s2gate"));
            assert!(config.store.unwrap().parse::<postgres::Config>().is_ok(), "{file}: the store's address parses");
            assert_eq!(config.zenoh_prefix, Some(format!("s2/{file}")));
        }
    }
}
