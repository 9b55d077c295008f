//! The house's order, read from its sources: in every crate the rooms (the top-level modules of
//! `src/`) depend on each other in one direction, with no module reaching back to itself through
//! `crate::` paths; the clients link no service; and ARCHITECTURE.md is short and names only
//! paths that exist. (The Python package has its
//! own test of the same rule: `python/tests/test_rooms.py`.)

use s2_e2e::root;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The crates of the workspace with a `src/` of their own (the test crate's is `common/`).
const CRATES: &[&str] = &[
    "proto",
    "services/engine",
    "services/board",
    "services/core",
    "services/gateway",
    "services/sim",
    "services/client",
    "services/cli",
    "services/robot",
    "services/ros",
    "python/native",
];

/// Every `.rs` file under `dir`.
fn sources(dir: &Path) -> Vec<PathBuf> {
    let (mut found, mut pending) = (Vec::new(), vec![dir.to_path_buf()]);
    while let Some(path) = pending.pop() {
        if path.is_dir() {
            pending.extend(std::fs::read_dir(&path).unwrap().map(|e| e.unwrap().path()));
        } else if path.extension().is_some_and(|e| e == "rs") {
            found.push(path);
        }
    }
    found
}

/// Each top-level module of the crate at `dir` and the top-level modules its code (tests aside)
/// names by `crate::`. The crate root and the binaries' roots are no rooms.
fn dependencies(dir: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let src = dir.join("src");
    let mut graph = BTreeMap::new();
    for path in sources(&src) {
        let relative = path.strip_prefix(&src).unwrap();
        let module = relative.iter().next().unwrap().to_str().unwrap().trim_end_matches(".rs").to_string();
        if ["lib", "main", "bin"].contains(&module.as_str()) {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        // Tests may reach anywhere; a comment's link is no import.
        let code: String = text
            .split("#[cfg(test)]")
            .next()
            .unwrap()
            .lines()
            .filter(|line| !line.trim_start().starts_with("//"))
            .collect::<Vec<_>>()
            .join("\n");
        let uses: &mut BTreeSet<String> = graph.entry(module.clone()).or_default();
        let mut name = |name: &str| {
            if !name.is_empty() && name != module && !name.starts_with(char::is_uppercase) {
                uses.insert(name.to_string());
            }
        };
        for (at, _) in code.match_indices("crate::") {
            let rest = &code[at + 7..];
            if let Some(group) = rest.strip_prefix('{') {
                for item in group.split('}').next().unwrap().split(',') {
                    name(item.trim().split("::").next().unwrap());
                }
            } else {
                name(&rest.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect::<String>());
            }
        }
    }
    graph
}

/// A cycle from `path`'s first module back to it, if there is one.
fn cycle_from(graph: &BTreeMap<String, BTreeSet<String>>, path: &mut Vec<String>) -> Option<Vec<String>> {
    let last = path.last().unwrap().clone();
    for next in graph.get(&last).into_iter().flatten() {
        if next == &path[0] {
            return Some([path.clone(), vec![next.clone()]].concat());
        }
        if !path.contains(next) {
            path.push(next.clone());
            if let Some(cycle) = cycle_from(graph, path) {
                return Some(cycle);
            }
            path.pop();
        }
    }
    None
}

#[test]
fn no_module_of_any_crate_depends_on_itself() {
    let (mut circles, mut modules) = (Vec::new(), 0);
    for krate in CRATES {
        let graph = dependencies(&root().join(krate));
        modules += graph.len();
        for module in graph.keys() {
            if let Some(cycle) = cycle_from(&graph, &mut vec![module.clone()]) {
                circles.push(format!("{krate}: {}", cycle.join(" → ")));
            }
        }
    }
    // The scan sees the modules and real edges.
    assert!(modules >= 60, "the scan found {modules} modules");
    let core = dependencies(&root().join("services/core"));
    assert!(core["worker"].contains("service") && core["http"].contains("service"), "{core:?}");
    assert!(circles.is_empty(), "import circles:\n{}", circles.join("\n"));
}

/// The file and folder paths a markdown text names in backticks: a token that ends in a source
/// or document extension, or whose first segment is a top-level entry of the repository or a
/// crate's usual folder. Each with the directory of the section it stands in (the backticked
/// path of its `##` or `###` heading, if any).
fn named_paths(text: &str) -> Vec<(String, Option<String>)> {
    const EXTENSIONS: &[&str] =
        &["rs", "md", "c", "h", "py", "toml", "json", "json5", "js", "sh", "ld", "css", "html", "svg"];
    const FOLDERS: &[&str] = &["src", "benches", "firmware", "tests", "examples"];
    let top: BTreeSet<String> =
        std::fs::read_dir(root()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    let mut section = None;
    let mut found = Vec::new();
    for line in text.lines() {
        let tokens: Vec<&str> = line.split('`').skip(1).step_by(2).collect();
        if line.starts_with("## ") || line.starts_with("### ") {
            section = tokens.first().filter(|t| root().join(t).is_dir()).map(std::string::ToString::to_string);
        }
        for token in tokens {
            let token = token.trim_end_matches([',', '.', ':']);
            if token.is_empty() || token.contains([' ', '*', '<', '{', '$', '=']) || token.contains("::") {
                continue;
            }
            let first = token.split('/').next().unwrap();
            let extension = token.rsplit_once('.').map(|(_, e)| e);
            let is_path = extension.is_some_and(|e| EXTENSIONS.contains(&e))
                || (token.contains('/') && (FOLDERS.contains(&first) || top.contains(first)));
            if is_path {
                found.push((token.to_string(), section.clone()));
            }
        }
    }
    found
}

#[test]
fn every_path_architecture_md_names_exists() {
    let text = std::fs::read_to_string(root().join("ARCHITECTURE.md")).unwrap();
    // Short enough to be read whole: rationale lives in the docs it explains.
    assert!(text.chars().count() <= 12_000, "ARCHITECTURE.md has {} characters", text.chars().count());
    let named = named_paths(&text);
    assert!(named.len() >= 30, "the scan found the paths: {named:?}");
    let missing: Vec<String> = named
        .iter()
        .filter(|(path, section)| {
            !root().join(path).exists() && !section.as_ref().is_some_and(|dir| root().join(dir).join(path).exists())
        })
        .map(|(path, section)| format!("{path} (in {})", section.as_deref().unwrap_or("the top")))
        .collect();
    assert!(missing.is_empty(), "ARCHITECTURE.md names paths that do not exist:\n{}", missing.join("\n"));
}

/// The packages `cargo tree` says `package` links (normal dependencies) with `features`.
fn linked(package: &str, features: &[&str]) -> BTreeSet<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = std::process::Command::new(cargo)
        .current_dir(root())
        .args(["tree", "--locked", "--offline", "-e", "normal", "--prefix", "none", "-p", package])
        .args(features)
        .output()
        .expect("cargo tree");
    assert!(out.status.success(), "cargo tree -p {package}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap().lines().filter_map(|l| l.split(' ').next()).map(String::from).collect()
}

#[test]
fn the_clients_link_no_service_and_an_http_only_client_no_zenoh() {
    const SERVICE: &[&str] = &["s2-core", "axum", "rusqlite", "postgres", "prometheus-client", "utoipa", "tower-http"];
    let http_only = linked("s2-client", &["--no-default-features"]);
    assert!(http_only.contains("ureq") && !http_only.contains("zenoh"), "{http_only:?}");
    for client in ["s2-client", "s2-cli", "s2-robot", "s2-ros"] {
        let crates = linked(client, &["--all-features"]);
        let served: Vec<&&str> = SERVICE.iter().filter(|name| crates.contains(**name)).collect();
        assert!(served.is_empty(), "{client} links service crates: {served:?}");
        println!("{client}: {} crates", crates.len());
    }
    println!("s2-client without zenoh: {} crates", http_only.len());
}
