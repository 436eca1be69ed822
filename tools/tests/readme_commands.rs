//! The `cargo test` and `cargo bench` commands the README and the model cards give for their
//! figures name packages, test and bench targets, and test filters that exist: a figure whose
//! command was renamed or moved to another package can no longer be regenerated, and nothing
//! else notices (the README once named `-p phantom --test sysid_mujoco` after the test had
//! moved to `phantom_tools`).
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The workspace's packages: name → folder.
fn packages() -> BTreeMap<String, PathBuf> {
    let root = std::fs::read_to_string(repo().join("Cargo.toml")).expect("Cargo.toml");
    let members = root
        .split("members = [")
        .nth(1)
        .and_then(|s| s.split(']').next())
        .expect("workspace members");
    members
        .split(',')
        .map(|m| m.trim().trim_matches('"'))
        .filter(|m| !m.is_empty())
        .map(|m| {
            let dir = repo().join(m);
            let manifest = std::fs::read_to_string(dir.join("Cargo.toml")).expect("manifest");
            let name = manifest
                .lines()
                .find_map(|l| l.strip_prefix("name = "))
                .map(|n| n.trim().trim_matches('"').to_string())
                .unwrap_or_else(|| panic!("{m}/Cargo.toml has no name"));
            (name, dir)
        })
        .collect()
}

/// One command as written: the file, the command text, and what it names.
#[derive(Debug, Default)]
struct Command {
    source: String,
    text: String,
    package: Option<String>,
    tests: Vec<String>,
    benches: Vec<String>,
    filter: Option<String>,
}

/// Reads the words of a `cargo test|bench …` command.
fn parse(source: &str, text: &str) -> Command {
    let mut c = Command {
        source: source.into(),
        text: text.into(),
        ..Command::default()
    };
    let words: Vec<&str> = text.split_whitespace().collect();
    let mut i = 0;
    while i < words.len() {
        let next = words
            .get(i + 1)
            .map(|w| w.trim_end_matches([',', '.', ')']));
        match words[i] {
            "-p" | "--package" => c.package = next.map(String::from),
            "--test" => c.tests.extend(next.map(String::from)),
            "--bench" => c.benches.extend(next.map(String::from)),
            // A bench's arguments after `--` are its own (`-- 2048`), not a test filter.
            "--" if text.starts_with("cargo bench") => break,
            "--" => {
                c.filter = (words[i + 1..].iter())
                    .find(|w| !w.starts_with('-') && !w.contains('='))
                    .map(|w| w.to_string());
                break;
            }
            _ => {}
        }
        i += 1;
    }
    c
}

/// Every `cargo test|bench` command of `text`: in fenced blocks a line, inline a backtick span
/// (which may run over a line break), and a figure marker's `run:` and `check:` lines
/// (`<!-- figure NAME`, `phantom figures`).
fn commands(source: &str, text: &str) -> Vec<Command> {
    let mut out = vec![];
    for marker in text.split("\n<!-- figure ").skip(1) {
        let head = marker.split("-->").next().unwrap_or_default();
        for line in head.lines() {
            let Some(cmd) = line.strip_prefix("run: ").or(line.strip_prefix("check: ")) else {
                continue;
            };
            if let Some(at) = cmd.find("cargo test").or_else(|| cmd.find("cargo bench")) {
                out.push(parse(source, &cmd[at..]));
            }
        }
    }
    let mut prose = String::new();
    for (k, part) in text.split("```").enumerate() {
        if k % 2 == 1 {
            for line in part.lines() {
                if let Some(at) = line.find("cargo test").or_else(|| line.find("cargo bench")) {
                    out.push(parse(source, &line[at..]));
                }
            }
        } else {
            prose.push_str(part);
            prose.push(' ');
        }
    }
    let joined = prose.replace('\n', " ");
    for (k, span) in joined.split('`').enumerate() {
        if k % 2 == 1 && (span.starts_with("cargo test") || span.starts_with("cargo bench")) {
            out.push(parse(source, span));
        }
        // A target continuing a command: "`cargo bench -p X --bench a`, `--bench b`".
        if k % 2 == 1 && (span.starts_with("--bench ") || span.starts_with("--test ")) {
            if let Some(prev) = out.last() {
                let mut c = parse(source, span);
                c.package = prev.package.clone();
                c.text = format!("{} … {span}", prev.text);
                out.push(c);
            }
        }
    }
    out
}

/// Whether `dir`'s package has the target `name` of `kind` (`tests`, `benches`): a file of that
/// name under the folder, or a `[[test]]`/`[[bench]]` of that name in the manifest.
fn target_file(dir: &Path, kind: &str, name: &str) -> Option<PathBuf> {
    let file = dir.join(kind).join(format!("{name}.rs"));
    if file.is_file() {
        return Some(file);
    }
    let main = dir.join(kind).join(name).join("main.rs");
    if main.is_file() {
        return Some(main);
    }
    let manifest = std::fs::read_to_string(dir.join("Cargo.toml")).ok()?;
    let section = if kind == "tests" {
        "[[test]]"
    } else {
        "[[bench]]"
    };
    manifest.split(section).skip(1).find_map(|s| {
        let named = s.lines().any(|l| l.trim() == format!("name = \"{name}\""));
        let path = s
            .lines()
            .find_map(|l| l.trim().strip_prefix("path = "))
            .map(|p| dir.join(p.trim_matches('"')));
        named.then(|| path.unwrap_or_else(|| dir.join(kind).join(format!("{name}.rs"))))
    })
}

fn problems(c: &Command, packages: &BTreeMap<String, PathBuf>) -> Vec<String> {
    let mut bad = vec![];
    let Some(p) = &c.package else {
        if !c.tests.is_empty() || !c.benches.is_empty() {
            bad.push(format!(
                "{}: `{}` names a target but no package",
                c.source, c.text
            ));
        }
        return bad;
    };
    let Some(dir) = packages.get(p) else {
        bad.push(format!("{}: `{}`: no package {p}", c.source, c.text));
        return bad;
    };
    let mut files = vec![];
    for (kind, names) in [("tests", &c.tests), ("benches", &c.benches)] {
        for n in names {
            match target_file(dir, kind, n) {
                Some(f) => files.push(f),
                None => bad.push(format!(
                    "{}: `{}`: package {p} has no {kind} target {n}",
                    c.source, c.text
                )),
            }
        }
    }
    if let Some(filter) = &c.filter {
        if files.is_empty() {
            files.extend(rust_files(&dir.join("tests")));
            files.extend(rust_files(&dir.join("src")));
        }
        let found = files.iter().any(|f| {
            std::fs::read_to_string(f).is_ok_and(|t| {
                t.split("fn ")
                    .skip(1)
                    .any(|s| s.split('(').next().is_some_and(|n| n.contains(filter)))
            })
        });
        if !found {
            bad.push(format!(
                "{}: `{}`: no test function matching `{filter}`",
                c.source, c.text
            ));
        }
    }
    bad
}

fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = vec![];
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                out.extend(rust_files(&p));
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    out
}

fn documents() -> Vec<(String, String)> {
    let mut docs = vec![(
        "README.md".to_string(),
        std::fs::read_to_string(repo().join("README.md")).expect("README.md"),
    )];
    let mut cards: Vec<PathBuf> = std::fs::read_dir(repo().join("models"))
        .expect("models/")
        .flatten()
        .map(|e| e.path().join("MODEL_CARD.md"))
        .filter(|p| p.is_file())
        .collect();
    cards.sort();
    for c in cards {
        let name = c.strip_prefix(repo()).unwrap_or(&c).display().to_string();
        docs.push((name, std::fs::read_to_string(&c).expect("card")));
    }
    docs
}

#[test]
fn every_figure_command_names_a_package_target_and_test_that_exist() {
    let packages = packages();
    assert!(packages.contains_key("phantom") && packages.contains_key("phantom_train"));
    let mut all = vec![];
    for (source, text) in documents() {
        all.extend(commands(&source, &text));
    }
    assert!(
        all.len() >= 30,
        "found only {} commands: {all:?}",
        all.len()
    );
    let bad: Vec<String> = all.iter().flat_map(|c| problems(c, &packages)).collect();
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn a_renamed_target_or_filter_is_caught() {
    let packages = packages();
    let text = "see (`cargo test -p phantom --test sysid_mujoco`, `cargo test -p phantom_core \
                --test nmpc_calibrated -- no_such_test --nocapture`, `cargo bench -p \
                phantom_train --bench twin`, `--bench no_such_bench`)\n\n```sh\ncargo test -p \
                phantom_nope\n```\n<!-- figure f\nrun: cargo bench -p phantom_core --bench \
                gone -- 2048\ncheck: none\n-->\n";
    let cmds = commands("t", text);
    let bad: Vec<String> = cmds.iter().flat_map(|c| problems(c, &packages)).collect();
    assert_eq!(bad.len(), 5, "{bad:#?}");
    for expected in [
        "package phantom_core has no benches target gone",
        "package phantom has no tests target sysid_mujoco",
        "no test function matching `no_such_test`",
        "no benches target no_such_bench",
        "no package phantom_nope",
    ] {
        assert!(
            bad.iter().any(|b| b.contains(expected)),
            "{expected}: {bad:#?}"
        );
    }
}
