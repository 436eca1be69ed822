//! The `cycles` example (the instruction counts of the README's "On the robot" and of the
//! Phantom measures table) runs on the fixture and on each bundled under-canopy model, loaded
//! as the node loads them: a node change that the example does not follow fails here, not in
//! a valgrind or qemu run weeks later.
mod common;

use std::process::Command;

/// `cycles N [extra…]` of this build; its stdout.
fn cycles(n: u32, extra: &[&str]) -> String {
    let exe = common::target_dir().join("examples/cycles");
    assert!(
        exe.is_file(),
        "{} missing: `cargo build -p phantom --example cycles`, or run the workspace's tests \
         (`cargo test --workspace` builds the examples)",
        exe.display()
    );
    let out = Command::new(&exe)
        .arg(n.to_string())
        .args(extra)
        .output()
        .expect("run the cycles example");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "cycles {n} {extra:?} failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// The checksum the example prints (the sum of the policy's v and ω over the cycles).
fn checksum(stdout: &str) -> f64 {
    stdout
        .trim()
        .rsplit(' ')
        .next()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no checksum in {stdout:?}"))
}

#[test]
fn the_cycles_example_runs_the_fixture_and_every_bundled_under_canopy_model() {
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut sums = Vec::new();
    for extra in [
        vec![],
        vec!["--bundled"],
        vec!["--bundled", "models/phantom"],
        vec!["--bundled", "models/vq_phantom"],
    ] {
        let extra: Vec<String> = extra
            .iter()
            .map(|a| {
                if a.starts_with("models/") {
                    repo.join(a).display().to_string()
                } else {
                    (*a).to_owned()
                }
            })
            .collect();
        let extra: Vec<&str> = extra.iter().map(String::as_str).collect();
        let out = cycles(3, &extra);
        assert!(out.starts_with("3 cycles, checksum "), "{out}");
        // The policy ran: its output is in the checksum (0 cycles sum to exactly 0).
        let sum = checksum(&out);
        assert!(sum.is_finite() && sum != 0.0, "{extra:?}: {out}");
        assert_eq!(checksum(&cycles(0, &extra)), 0.0);
        sums.push(sum);
    }
    // Four different networks: four different sums.
    for (i, a) in sums.iter().enumerate() {
        for b in &sums[i + 1..] {
            assert_ne!(a, b, "{sums:?}");
        }
    }
}
