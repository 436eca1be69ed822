//! The twin training and evaluation drive: `TwinParams::default()` (what the package's
//! `params/twin.yaml` holds, a core test checks it) or a params file given with `--twin`, such as
//! the one `phantom sysid --out` writes from field bags. The tasks' domain randomisation is
//! drawn on top of it, so a calibrated twin reaches the policies.
use std::path::Path;

use anyhow::Context as _;
use phantom_core::twin::TwinParams;

/// The twin of `--twin FILE`, or the default twin without one.
pub fn load_or_default(path: Option<&Path>) -> anyhow::Result<TwinParams> {
    let Some(path) = path else {
        return Ok(TwinParams::default());
    };
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    parse(&text).with_context(|| format!("twin params {}", path.display()))
}

/// Parses a twin params file (`twin: ros__parameters: {...}`) and checks it.
pub fn parse(text: &str) -> anyhow::Result<TwinParams> {
    Ok(TwinParams::from_params_file(text)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_package_file_is_the_default_and_bad_files_say_why() {
        let shipped = include_str!("../../params/twin.yaml");
        assert_eq!(
            parse(shipped).expect("params/twin.yaml"),
            TwinParams::default()
        );
        let calibrated = "twin:\n  ros__parameters:\n    effects: [omega_gain]\n    omega_gain:\n      gain: 0.45\n";
        let p = parse(calibrated).expect("calibrated");
        assert_eq!(p.omega_gain.gain, 0.45);
        for (text, says) in [
            (
                "nmpc:\n  ros__parameters: {}\n",
                "no `twin: ros__parameters:`",
            ),
            (
                "twin:\n  ros__parameters:\n    omega_gainn: {}\n",
                "omega_gainn",
            ),
            ("twin:\n  ros__parameters:\n    dt_s: -1\n", "dt_s"),
        ] {
            let e = format!("{:#}", parse(text).expect_err(text));
            assert!(e.contains(says), "{text}: {e}");
        }
    }
}
