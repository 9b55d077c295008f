//! Who is asking: bearer tokens (HTTP `Authorization: Bearer T`, zenoh query attachment T) mapped
//! to a user, a group and a role by a tokens file of SHA-256 hashes (`deploy/tokens.example.toml`),
//! re-read on SIGHUP. Without a tokens file a service makes one local admin token, keeps it in
//! `DATA/local-token` and only listens on loopback.

use crate::quota::Quotas;
use s2_client::token::{hash, new_token};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::RwLock;

/// What a caller may do, as the tokens file names it (`user` or `admin`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Sees, submits and cancels its own jobs only.
    User,
    /// Sees and cancels every job, may submit for another owner, and may use the admin actions.
    Admin,
    /// Reads `/metrics` (without owner names) and nothing else: a monitoring system's token.
    Metrics,
}

/// An authenticated caller.
#[derive(Debug, Clone, PartialEq)]
pub struct Identity {
    /// User name; the jobs the caller submits are owned by it.
    pub user: String,
    /// Group whose quotas apply over the service's own (a `[group.NAME]` section of the
    /// tokens file); `None` for no group.
    pub group: Option<String>,
    /// What the caller may do.
    pub role: Role,
}

impl Identity {
    /// A caller `name` with the user role, in no group.
    pub fn user(name: &str) -> Identity {
        Identity { user: name.into(), group: None, role: Role::User }
    }

    /// A caller `name` with the admin role, in no group.
    pub fn admin(name: &str) -> Identity {
        Identity { user: name.into(), group: None, role: Role::Admin }
    }

    /// Whether the caller has the admin role.
    pub fn is_admin(&self) -> bool {
        self.role == Role::Admin
    }

    /// Users see their own jobs; admins see every job.
    pub fn may_see(&self, owner: &str) -> bool {
        self.is_admin() || self.user == owner
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct TokenEntry {
    user: String,
    #[serde(default)]
    group: Option<String>,
    #[serde(default = "user_role")]
    role: Role,
    /// Hex SHA-256 of the token.
    sha256: String,
}

fn user_role() -> Role {
    Role::User
}

/// The tokens file.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct TokensFile {
    #[serde(default)]
    token: Vec<TokenEntry>,
    /// Quotas for every member of a group (over the service's own).
    #[serde(default)]
    group: BTreeMap<String, Quotas>,
    /// Quotas of one user (over the group's).
    #[serde(default)]
    user: BTreeMap<String, Quotas>,
}

/// Why the tokens could not be loaded, or the local token could not be kept.
#[derive(Debug, thiserror::Error)]
pub enum AuthError {
    /// The tokens file could not be read, or is not valid TOML, or has keys it does not know.
    #[error(transparent)]
    File(#[from] crate::config::TomlFileError),
    /// A token's `sha256` is not 64 hex digits.
    #[error("{path}: token {index} (user {user:?}): sha256 must be 64 hex digits")]
    BadHash {
        /// The tokens file, as given.
        path: String,
        /// Position of the `[[token]]` entry in the file, counting from 0.
        index: usize,
        /// The entry's user.
        user: String,
    },
    /// A token's user name cannot be one (it is a chunk of zenoh keys).
    #[error("{path}: token {index} (user {user:?}): {error}")]
    BadUser {
        /// The tokens file, as given.
        path: String,
        /// Position of the `[[token]]` entry in the file, counting from 0.
        index: usize,
        /// The entry's user.
        user: String,
        /// What is wrong with the name.
        error: s2_proto::zenoh_api::UserNameError,
    },
    /// A token names a group that has no `[group.NAME]` section.
    #[error("{path}: token {index} (user {user:?}) names group {group:?}, which has no [group.{group}] section")]
    UnknownGroup {
        /// The tokens file, as given.
        path: String,
        /// Position of the `[[token]]` entry in the file, counting from 0.
        index: usize,
        /// The entry's user.
        user: String,
        /// The group it names.
        group: String,
    },
    /// The local token could not be written.
    #[error("writing the local token {path}: {error}")]
    Write {
        /// The local token file, `DATA/local-token`.
        path: String,
        /// The I/O error.
        error: std::io::Error,
    },
}

/// Hashed tokens → identities.
#[derive(Debug, Default)]
struct Table {
    identities: BTreeMap<String, Identity>,
    groups: BTreeMap<String, Quotas>,
    users: BTreeMap<String, Quotas>,
}

/// Where the tokens come from.
#[derive(Debug, Clone)]
enum Source {
    File(PathBuf),
    /// One generated admin token (the token itself, to hand to local clients), and the file
    /// that keeps it.
    Local(String, Option<PathBuf>),
}

/// The credentials a service accepts.
#[derive(Debug)]
pub struct Auth {
    source: Source,
    table: RwLock<Table>,
}

fn read_table(path: &Path) -> Result<Table, AuthError> {
    let shown = path.display().to_string();
    if let Ok(meta) = std::fs::metadata(path) {
        use std::os::unix::fs::PermissionsExt;
        let mode = meta.permissions().mode() & 0o777;
        if mode & 0o077 != 0 {
            tracing::warn!(tokens = %shown, mode = format!("{mode:o}"), "the tokens file is open to other users; 0600 keeps its hashes and quotas private");
        }
    }
    let file: TokensFile = crate::config::read_toml(path)?;
    let mut identities = BTreeMap::new();
    for (index, entry) in file.token.into_iter().enumerate() {
        let digest = entry.sha256.to_ascii_lowercase();
        if digest.len() != 64 || !digest.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(AuthError::BadHash { path: shown, index, user: entry.user });
        }
        if let Err(error) = s2_proto::zenoh_api::check_user_name(&entry.user) {
            return Err(AuthError::BadUser { path: shown, index, user: entry.user, error });
        }
        if let Some(group) = entry.group.as_ref().filter(|g| !file.group.contains_key(*g)) {
            return Err(AuthError::UnknownGroup { path: shown, index, user: entry.user, group: group.clone() });
        }
        identities.insert(digest, Identity { user: entry.user, group: entry.group, role: entry.role });
    }
    Ok(Table { identities, groups: file.group, users: file.user })
}

impl Auth {
    /// Tokens from a tokens file.
    pub fn from_file(path: &Path) -> Result<Auth, AuthError> {
        Ok(Auth { table: RwLock::new(read_table(path)?), source: Source::File(path.to_path_buf()) })
    }

    /// One admin token for `user`, kept in `DATA/local-token` (made when missing, readable by
    /// its owner only) so that clients and restarts find it.
    pub fn local(data: &Path, user: &str) -> Result<Auth, AuthError> {
        let path = data.join("local-token");
        let write_error = |error| AuthError::Write { path: path.display().to_string(), error };
        let token = match std::fs::read_to_string(&path) {
            Ok(text) if !text.trim().is_empty() => text.trim().to_string(),
            _ => {
                let token = new_token();
                std::os::unix::fs::DirBuilderExt::mode(std::fs::DirBuilder::new().recursive(true), 0o700)
                    .create(data)
                    .map_err(write_error)?;
                let mut options = std::fs::OpenOptions::new();
                options.write(true).create(true).truncate(true);
                #[cfg(unix)]
                std::os::unix::fs::OpenOptionsExt::mode(&mut options, 0o600);
                let mut file = options.open(&path).map_err(write_error)?;
                std::io::Write::write_all(&mut file, format!("{token}\n").as_bytes()).map_err(write_error)?;
                token
            }
        };
        let mut auth = Auth::single(token.clone(), Identity::admin(user));
        auth.source = Source::Local(token, Some(path));
        Ok(auth)
    }

    /// Exactly one token, not stored anywhere (services inside a process, tests).
    pub fn single(token: String, identity: Identity) -> Auth {
        let identities = BTreeMap::from([(hash(&token), identity)]);
        Auth { table: RwLock::new(Table { identities, ..Table::default() }), source: Source::Local(token, None) }
    }

    /// The generated token of a local service; `None` with a tokens file.
    pub fn local_token(&self) -> Option<&str> {
        match &self.source {
            Source::Local(token, _) => Some(token),
            Source::File(_) => None,
        }
    }

    /// Where the local token is kept, if anywhere.
    pub fn local_token_file(&self) -> Option<&Path> {
        match &self.source {
            Source::Local(_, path) => path.as_deref(),
            Source::File(_) => None,
        }
    }

    /// Re-read the tokens file; on an error the tokens in force stay. Returns how many tokens
    /// are now accepted.
    pub fn reload(&self) -> Result<usize, AuthError> {
        let Source::File(path) = &self.source else { return Ok(self.table.read().unwrap().identities.len()) };
        let table = read_table(path)?;
        let count = table.identities.len();
        *self.table.write().unwrap() = table;
        Ok(count)
    }

    /// Whose token this is.
    pub fn identify(&self, token: &str) -> Option<Identity> {
        self.table.read().unwrap().identities.get(&hash(token.trim())).cloned()
    }

    /// The identity of a user of the tokens file (its first token's), for their quotas.
    pub fn identity_of(&self, user: &str) -> Option<Identity> {
        self.table.read().unwrap().identities.values().find(|who| who.user == user).cloned()
    }

    /// `base` with the caller's group's quotas over it, then the caller's own.
    pub fn quotas(&self, who: &Identity, base: &Quotas) -> Quotas {
        let table = self.table.read().unwrap();
        let mut quotas = base.clone();
        if let Some(group) = who.group.as_ref().and_then(|g| table.groups.get(g)) {
            quotas = group.over(&quotas);
        }
        if let Some(user) = table.users.get(&who.user) {
            quotas = user.over(&quotas);
        }
        quotas
    }
}

/// Whether an HTTP address stays on this machine.
pub fn is_loopback(addr: &std::net::SocketAddr) -> bool {
    addr.ip().is_loopback()
}

/// Whether a zenoh endpoint (`tcp/127.0.0.1:7447`, `unixsock-stream/PATH`, …) stays on this
/// machine.
pub fn is_loopback_endpoint(endpoint: &str) -> bool {
    let (protocol, address) = endpoint.split_once('/').unwrap_or(("", endpoint));
    if protocol.starts_with("unixsock") {
        return true;
    }
    let address = address.split('#').next().unwrap_or(address);
    let host = match address.rsplit_once(':') {
        Some((host, _port)) => host.trim_start_matches('[').trim_end_matches(']'),
        None => address,
    };
    host == "localhost" || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("s2-auth-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn tokens_file_maps_hashes_to_identities_and_layers_quotas() {
        let dir = scratch("file");
        let path = dir.join("tokens.toml");
        let text = format!(
            "[[token]]\nuser = \"ada\"\ngroup = \"neuro\"\nsha256 = \"{}\"\n\n[[token]]\nuser = \"root\"\nrole = \"admin\"\nsha256 = \"{}\"\n\n[group.neuro]\nmax_queued_per_user = 5\nboard_seconds_per_day = 60\n\n[user.ada]\nboard_seconds_per_day = 600\n",
            hash("ada-secret"),
            hash("root-secret").to_uppercase()
        );
        std::fs::write(&path, text).unwrap();
        let auth = Auth::from_file(&path).unwrap();
        let ada = auth.identify("ada-secret").unwrap();
        assert_eq!((ada.user.as_str(), ada.group.as_deref(), ada.role), ("ada", Some("neuro"), Role::User));
        assert!(auth.identify("root-secret").unwrap().is_admin());
        assert_eq!(auth.identify("guess"), None);
        let base = Quotas { max_queued_per_user: Some(20), max_steps_per_job: Some(1000), ..Quotas::default() };
        let quotas = auth.quotas(&ada, &base);
        assert_eq!(quotas.max_queued_per_user, Some(5));
        assert_eq!(quotas.max_steps_per_job, Some(1000));
        assert_eq!(quotas.board_seconds_per_day, Some(600));
        assert_eq!(auth.quotas(&Identity::user("bob"), &base), base);

        // A broken file on reload keeps the tokens in force.
        std::fs::write(&path, "[[token]]\nuser = \"eve\"\nsha256 = \"xyz\"\n").unwrap();
        let error = auth.reload().unwrap_err().to_string();
        assert!(error.contains("token 0 (user \"eve\"): sha256 must be 64 hex digits"), "{error}");
        assert!(auth.identify("ada-secret").is_some());
        std::fs::write(&path, format!("[[token]]\nuser = \"eve\"\nsha256 = \"{}\"\n", hash("eve-secret"))).unwrap();
        assert_eq!(auth.reload().unwrap(), 1);
        assert!(auth.identify("ada-secret").is_none());
        assert_eq!(auth.identify("eve-secret").unwrap().user, "eve");
    }

    #[test]
    fn the_example_tokens_file_is_valid() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/tokens.example.toml");
        let auth = Auth::from_file(&path).unwrap();
        let ada = auth.identify("ada-example-token").unwrap();
        assert_eq!(auth.quotas(&ada, &Quotas::default()).board_seconds_per_day, Some(10800));
        assert_eq!(auth.identify("arm-example-token").unwrap().group.as_deref(), Some("robots"));
        assert!(auth.identify("admin-example-token").unwrap().is_admin());
    }

    #[test]
    fn unknown_groups_and_keys_are_refused_with_their_place() {
        let dir = scratch("bad");
        let path = dir.join("tokens.toml");
        std::fs::write(&path, format!("[[token]]\nuser = \"ada\"\ngroup = \"x\"\nsha256 = \"{}\"\n", hash("t")))
            .unwrap();
        let error = Auth::from_file(&path).unwrap_err().to_string();
        assert!(error.contains("names group \"x\", which has no [group.x] section"), "{error}");
        std::fs::write(&path, "[[token]]\nuser = \"ada\"\nsha265 = \"00\"\n").unwrap();
        let error = Auth::from_file(&path).unwrap_err().to_string();
        assert!(error.contains("unknown field `sha265`"), "{error}");
        std::fs::write(&path, format!("[[token]]\nuser = \"ada/*\"\nsha256 = \"{}\"\n", hash("t"))).unwrap();
        let error = Auth::from_file(&path).unwrap_err().to_string();
        assert!(error.contains("token 0 (user \"ada/*\"): a user name holds only ASCII letters"), "{error}");
    }

    #[test]
    fn the_local_token_is_made_once_and_kept() {
        let dir = scratch("local");
        let first = Auth::local(&dir, "me").unwrap();
        let token = first.local_token().unwrap().to_string();
        assert_eq!(token.len(), 32);
        assert!(first.identify(&token).unwrap().is_admin());
        let again = Auth::local(&dir, "me").unwrap();
        assert_eq!(again.local_token(), Some(token.as_str()));
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(dir.join("local-token")).unwrap().permissions().mode();
            assert_eq!(mode & 0o077, 0, "the token file is private");
        }
    }

    #[test]
    fn loopback_endpoints() {
        for local in ["tcp/127.0.0.1:7447", "tcp/[::1]:7447", "tcp/localhost:1", "unixsock-stream//tmp/s2.sock"] {
            assert!(is_loopback_endpoint(local), "{local}");
        }
        for remote in ["tcp/0.0.0.0:7447", "tcp/[::]:0", "tcp/192.168.1.5:7447", "tcp/router.lab:7447"] {
            assert!(!is_loopback_endpoint(remote), "{remote}");
        }
    }
}
