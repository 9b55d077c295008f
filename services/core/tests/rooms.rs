//! The service core's rooms depend on each other in one direction: no module reaches, through
//! `crate::` paths, back to itself. (ARCHITECTURE.md writes the direction down.)

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Each top-level module of `src/` and the top-level modules its code names by `crate::`.
fn dependencies() -> BTreeMap<String, BTreeSet<String>> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut graph = BTreeMap::new();
    let mut files = vec![src.clone()];
    while let Some(path) = files.pop() {
        if path.is_dir() {
            files.extend(std::fs::read_dir(&path).unwrap().map(|e| e.unwrap().path()));
            continue;
        }
        let relative = path.strip_prefix(&src).unwrap();
        let module = relative.iter().next().unwrap().to_str().unwrap().trim_end_matches(".rs").to_string();
        if module == "lib" {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        // Tests may reach anywhere.
        let code = text.split("#[cfg(test)]").next().unwrap();
        let uses: &mut BTreeSet<String> = graph.entry(module.clone()).or_default();
        for (at, _) in code.match_indices("crate::") {
            let name: String = code[at + 7..].chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
            if !name.is_empty() && name != module {
                uses.insert(name);
            }
        }
        for group in code.split("use crate::{").skip(1) {
            let inside = group.split('}').next().unwrap();
            for name in inside.split(',').map(|s| s.trim().split("::").next().unwrap().to_string()) {
                if !name.is_empty() && name != module && !name.starts_with(char::is_uppercase) {
                    uses.insert(name);
                }
            }
        }
    }
    graph
}

/// A cycle through `module`, if there is one.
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
fn no_module_of_the_service_core_depends_on_itself() {
    let graph = dependencies();
    assert!(graph.len() >= 15, "the scan found the modules: {graph:?}");
    // The scan sees real edges.
    assert!(graph["worker"].contains("service") && graph["http"].contains("service"), "{graph:?}");
    for module in graph.keys() {
        if let Some(cycle) = cycle_from(&graph, &mut vec![module.clone()]) {
            panic!("import circle: {}", cycle.join(" → "));
        }
    }
}
