//! The crate's module graph, read from its `use` declarations: no module imports one that
//! imports it back, directly or round a circle. (A parent module's own items are not counted
//! as an import of the parent when a child names them through `super::`: Rust's module tree
//! makes a child part of its parent.)

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Every `.rs` file under `dir`, sorted.
fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// The module path of a source file: `generate/layer.rs` is ["generate", "layer"], a `mod.rs`
/// its folder's, `lib.rs` and `main.rs` the root. The binary's modules (`main.rs`, `cmd/`)
/// are under "bin".
fn module_of(src: &Path, file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(src).unwrap();
    let mut parts: Vec<String> = rel
        .iter()
        .map(|c| c.to_str().unwrap().trim_end_matches(".rs").to_string())
        .collect();
    if matches!(
        parts.last().map(String::as_str),
        Some("mod" | "lib" | "main")
    ) {
        parts.pop();
    }
    if rel == Path::new("main.rs") || rel.starts_with("cmd") {
        parts.insert(0, "bin".into());
    }
    parts
}

/// The `use` declarations of a file, each joined onto one line, comments dropped.
fn uses(text: &str) -> Vec<String> {
    let code: String = text
        .lines()
        .map(|l| l.split("//").next().unwrap())
        .collect::<Vec<_>>()
        .join("\n");
    let mut out = Vec::new();
    let mut rest = code.as_str();
    while let Some(at) = rest.find("use ") {
        let before = &rest[..at];
        let starts_item = before.is_empty()
            || before.ends_with('\n')
            || before.ends_with(' ')
            || before.ends_with('{')
            || before.ends_with(';');
        let tail = &rest[at + 4..];
        let end = tail.find(';').unwrap_or(tail.len());
        if starts_item {
            out.push(tail[..end].split_whitespace().collect::<Vec<_>>().join(" "));
        }
        rest = &tail[end.min(tail.len())..];
    }
    out
}

/// The paths a use tree names, brace groups expanded: `super::{a::X, b}` gives `super::a::X`
/// and `super::b`.
fn expand(tree: &str) -> Vec<String> {
    let tree = tree.replace(' ', "");
    let Some(open) = tree.find('{') else {
        return vec![tree];
    };
    let close = tree.rfind('}').unwrap();
    let (prefix, inner) = (&tree[..open], &tree[open + 1..close]);
    let mut parts = Vec::new();
    let (mut depth, mut start) = (0, 0);
    for (i, c) in inner.char_indices() {
        match c {
            '{' => depth += 1,
            '}' => depth -= 1,
            ',' if depth == 0 => {
                parts.push(&inner[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    parts.push(&inner[start..]);
    parts
        .into_iter()
        .filter(|p| !p.is_empty())
        .flat_map(|p| expand(&format!("{prefix}{p}")))
        .collect()
}

#[test]
fn no_module_imports_one_that_imports_it_back() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&src, &mut files);
    let modules: BTreeSet<Vec<String>> = files.iter().map(|f| module_of(&src, f)).collect();
    let mut edges: BTreeMap<Vec<String>, BTreeSet<Vec<String>>> = BTreeMap::new();
    for f in &files {
        let me = module_of(&src, f);
        let is_dir_module = f.file_name().is_some_and(|n| n == "mod.rs");
        let text = std::fs::read_to_string(f).unwrap();
        for tree in uses(&text) {
            for path in expand(&tree) {
                let segs: Vec<&str> = path.split("::").collect();
                // Resolve to an absolute module path.
                let (mut base, rest): (Vec<String>, &[&str]) = match segs[0] {
                    "crate" => {
                        let root = if me.first().is_some_and(|m| m == "bin") {
                            vec!["bin".to_string()]
                        } else {
                            vec![]
                        };
                        (root, &segs[1..])
                    }
                    "super" => {
                        // `super` of a folder's mod.rs is the folder's parent.
                        let mut b = me.clone();
                        if !is_dir_module || !b.is_empty() {
                            b.pop();
                        }
                        let mut k = 1;
                        while segs.get(k) == Some(&"super") {
                            b.pop();
                            k += 1;
                        }
                        (b, &segs[k..])
                    }
                    "self" => (me.clone(), &segs[1..]),
                    _ => continue, // another crate, or std
                };
                // The longest module prefix the path names.
                let mut target = base.clone();
                for s in rest {
                    base.push(s.to_string());
                    if modules.contains(&base) {
                        target = base.clone();
                    } else {
                        break;
                    }
                }
                // A parent's own items, seen from its child, are not an import edge.
                let is_ancestor = target.len() < me.len() && me.starts_with(&target);
                if target != me && !is_ancestor {
                    edges.entry(me.clone()).or_default().insert(target);
                }
            }
        }
    }
    assert!(
        edges.values().map(BTreeSet::len).sum::<usize>() > 50,
        "the use declarations were not read: {edges:?}"
    );
    // Depth-first search for a circle.
    fn visit(
        m: &Vec<String>,
        edges: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
        state: &mut BTreeMap<Vec<String>, u8>,
        stack: &mut Vec<Vec<String>>,
    ) -> Option<Vec<Vec<String>>> {
        match state.get(m) {
            Some(2) => return None,
            Some(1) => {
                let from = stack.iter().position(|s| s == m).unwrap();
                let mut circle = stack[from..].to_vec();
                circle.push(m.clone());
                return Some(circle);
            }
            _ => {}
        }
        state.insert(m.clone(), 1);
        stack.push(m.clone());
        for n in edges.get(m).into_iter().flatten() {
            if let Some(c) = visit(n, edges, state, stack) {
                return Some(c);
            }
        }
        stack.pop();
        state.insert(m.clone(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for m in &modules {
        if let Some(circle) = visit(m, &edges, &mut state, &mut Vec::new()) {
            let names: Vec<String> = circle.iter().map(|m| m.join("::")).collect();
            panic!("import circle: {}", names.join(" -> "));
        }
    }
}

#[test]
fn the_reader_expands_use_trees_as_rust_does() {
    assert_eq!(
        expand("super::{beams::{ObjectBeams, PlacedMesh}, layer::Layer}"),
        vec![
            "super::beams::ObjectBeams",
            "super::beams::PlacedMesh",
            "super::layer::Layer"
        ]
    );
    assert_eq!(
        uses("use a::b;\n// use c::d;\n  use e::{\n f,\n g };\nfn x() {}"),
        vec!["a::b", "e::{ f, g }"]
    );
}
