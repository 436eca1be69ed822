//! Every model card's evaluation figures, measured again: each ```` ```eval ```` block of a
//! `models/*/MODEL_CARD.md` is run with a small episode budget, and a figure that is off by
//! more than its stated spread, widened for the budget, fails the test naming the card, the
//! figure, and the claimed and measured values.
//!
//! A card states its evaluation figures in this form (models/README.md, "Figures"):
//!
//! ````text
//! ```eval
//! phantom eval --task row-change --model models/row_change --episodes 200 --json
//! {"success_rate":0.975,"ood_rate":0.7695,...}
//! ± {"success_rate":0.022,"ood_rate":0.058,...}
//! ```
//! ````
//!
//! the command as a user types it from the checkout, the line it printed, and the 95 %
//! interval's half-width of each rate. A rate p over N episodes has the Agresti–Coull
//! half-width s = z·√(p̃(1 − p̃)/(N + z²)), p̃ = (pN + z²/2)/(N + z²), z = 1.96. For the
//! success, collision and time-out rates that is the binomial interval; the OOD rate is a share
//! of commands, correlated within an episode, and the same formula over episodes bounds its
//! spread from above (a mean of N per-episode shares in [0, 1] has a variance of at most
//! p(1 − p)/N). The test checks that each stated spread is that value, so a card cannot widen
//! its own tolerance, and compares a run of n episodes with the card's N-episode figure: the
//! difference of two such estimates has the half-width s·√(1 + (N + z²)/(n + z²)).
//!
//! `cargo test -p phantom_train --test model_cards` (set `PHANTOM_CARD_EPISODES` for another
//! budget; a multiple of the eval's 8 environments).
use std::path::{Path, PathBuf};

use clap::Parser;
use phantom_train::eval::{run, EvalArgs};
use serde_json::{Map, Value};

/// z of a two-sided 95 % interval.
const Z: f64 = 1.96;
/// Episodes each card's command is re-run with (five per environment of the eval's eight).
const DEFAULT_BUDGET: usize = 40;
/// The figures of a report that are rates over episodes (the rest, `episodes`, is a count).
const RATES: [&str; 4] = ["success_rate", "ood_rate", "collision_rate", "timeout_rate"];

/// `phantom eval`'s arguments, as the CLI parses them.
#[derive(Debug, Parser)]
#[command(name = "phantom eval")]
struct EvalCommand {
    #[command(flatten)]
    args: EvalArgs,
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the train crate sits in the workspace")
        .to_path_buf()
}

fn budget() -> usize {
    std::env::var("PHANTOM_CARD_EPISODES")
        .ok()
        .map(|v| {
            v.parse()
                .expect("PHANTOM_CARD_EPISODES: a number of episodes")
        })
        .unwrap_or(DEFAULT_BUDGET)
}

/// One ```` ```eval ```` block of a card.
#[derive(Debug)]
struct Claim {
    /// The command line, `phantom eval ...`.
    command: String,
    /// The report the card quotes.
    report: Map<String, Value>,
    /// The stated half-width of each rate's 95 % interval.
    spread: Map<String, Value>,
}

/// The ```` ```eval ```` blocks of `card`'s text.
fn claims(card: &str, text: &str) -> Vec<Claim> {
    text.split("```eval\n")
        .skip(1)
        .map(|block| {
            let block = block
                .split("\n```")
                .next()
                .unwrap_or_else(|| panic!("{card}: an eval block is not closed"));
            let lines: Vec<&str> = block.lines().collect();
            let [command, report, spread] = lines[..] else {
                panic!("{card}: an eval block holds the command, its output and `± {{...}}`, not {lines:?}")
            };
            let object = |text: &str, what: &str| -> Map<String, Value> {
                match serde_json::from_str(text) {
                    Ok(Value::Object(m)) => m,
                    _ => panic!("{card}: the {what} of `{command}` is not a JSON object: {text}"),
                }
            };
            let spread = spread
                .strip_prefix("± ")
                .unwrap_or_else(|| panic!("{card}: the spread line starts with `± `: {spread}"));
            Claim {
                command: command.to_owned(),
                report: object(report, "output"),
                spread: object(spread, "spread"),
            }
        })
        .collect()
}

/// Half-width of the 95 % Agresti–Coull interval of a rate `p` over `n` episodes.
fn spread(p: f64, n: f64) -> f64 {
    let n_tilde = n + Z * Z;
    let p_tilde = (p * n + Z * Z / 2.0) / n_tilde;
    Z * (p_tilde * (1.0 - p_tilde) / n_tilde).sqrt()
}

fn number(m: &Map<String, Value>, key: &str, card: &str, command: &str) -> f64 {
    m.get(key)
        .and_then(Value::as_f64)
        .unwrap_or_else(|| panic!("{card}: `{command}` states no {key}"))
}

/// Runs `claim` with `n` episodes; returns what is wrong with the card, if anything.
fn check(card: &str, claim: &Claim, n: usize) -> Vec<String> {
    let words: Vec<&str> = claim.command.split_whitespace().collect();
    assert!(
        words.starts_with(&["phantom", "eval"]),
        "{card}: an eval block's command starts with `phantom eval`: {}",
        claim.command
    );
    let mut args = EvalCommand::try_parse_from(
        std::iter::once("phantom eval").chain(words[2..].iter().copied()),
    )
    .unwrap_or_else(|e| panic!("{card}: `{}` does not parse: {e}", claim.command))
    .args;
    let episodes_claimed = args.episodes as f64;
    args.episodes = n;
    // The card's paths are the checkout's, as a user types them from it.
    args.model = repo().join(&args.model);
    args.twin = args.twin.map(|t| repo().join(t));
    args.task_settings.task_params = args.task_settings.task_params.map(|p| repo().join(p));
    args.json = true;
    let measured = run(&args).unwrap_or_else(|e| panic!("{card}: `{}`: {e:#}", claim.command));
    let measured = serde_json::to_value(&measured).expect("report as JSON");
    let mut wrong = Vec::new();
    for key in RATES {
        let Some(claimed) = claim.report.get(key).and_then(Value::as_f64) else {
            continue;
        };
        let stated = number(&claim.spread, key, card, &claim.command);
        let expected = spread(claimed, episodes_claimed);
        if (stated - expected).abs() > 0.0015 {
            wrong.push(format!(
                "{card}: {key} {claimed} over {episodes_claimed} episodes has the 95 % spread \
                 ±{expected:.3}, but the card states ±{stated}"
            ));
        }
        let got = measured[key].as_f64().expect("a measured rate");
        let n_tilde = |n: f64| n + Z * Z;
        let tolerance = stated * (1.0 + n_tilde(episodes_claimed) / n_tilde(n as f64)).sqrt();
        if (got - claimed).abs() > tolerance {
            wrong.push(format!(
                "{card}: {key} claimed {claimed} (±{stated}, {episodes_claimed} episodes), \
                 measured {got:.4} over {n} episodes: off by {:.4}, more than the {tolerance:.4} \
                 that {n} episodes allow\n  ({})",
                (got - claimed).abs(),
                claim.command
            ));
        }
    }
    wrong
}

/// Checks every eval block of `models/<name>/MODEL_CARD.md`.
fn card(name: &str) {
    let card = format!("models/{name}/MODEL_CARD.md");
    let text = std::fs::read_to_string(repo().join(&card)).expect("the card");
    let claims = claims(&card, &text);
    assert!(!claims.is_empty(), "{card} has no ```eval block");
    let n = budget();
    let wrong: Vec<String> = claims.iter().flat_map(|c| check(&card, c, n)).collect();
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

/// The cards the tests below check: every model folder's.
const CARDS: [&str; 9] = [
    "waypoint",
    "waypoint_vq",
    "waypoint_wide",
    "under_canopy",
    "under_canopy_vq",
    "phantom",
    "vq_phantom",
    "row_change",
    "row_change_vq",
];

#[test]
fn every_model_folder_has_a_checked_card() {
    for entry in std::fs::read_dir(repo().join("models")).expect("models/") {
        let path = entry.expect("a models/ entry").path();
        if path.is_dir() {
            let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
            let name = name.unwrap_or_default();
            assert!(
                CARDS.contains(&name.as_str()),
                "models/{name} has no test here"
            );
        }
    }
    for name in CARDS {
        let card = repo().join(format!("models/{name}/MODEL_CARD.md"));
        assert!(card.exists(), "{} is missing", card.display());
    }
    let index = std::fs::read_to_string(repo().join("README.md")).expect("README.md");
    for name in CARDS {
        let link = format!("models/{name}/MODEL_CARD.md");
        assert!(index.contains(&link), "README.md does not link {link}");
    }
}

#[test]
fn spread_is_the_agresti_coull_half_width() {
    // 195 of 200: p̃ = 0.9660, half-width 0.0249; 200 of 200 is not ±0.
    assert!((spread(0.975, 200.0) - 0.0249).abs() < 5e-4);
    assert!((spread(1.0, 200.0) - 0.0133).abs() < 5e-4);
    assert!((spread(0.0, 200.0) - 0.0133).abs() < 5e-4);
}

#[test]
fn waypoint() {
    card("waypoint");
}

#[test]
fn waypoint_vq() {
    card("waypoint_vq");
}

#[test]
fn under_canopy() {
    card("under_canopy");
}

#[test]
fn under_canopy_vq() {
    card("under_canopy_vq");
}

#[test]
fn row_change() {
    card("row_change");
}

#[test]
fn row_change_vq() {
    card("row_change_vq");
}

#[test]
fn phantom() {
    card("phantom");
}

#[test]
fn vq_phantom() {
    card("vq_phantom");
}

#[test]
fn waypoint_wide() {
    card("waypoint_wide");
}
