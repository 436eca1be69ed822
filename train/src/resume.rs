//! What the resumable runs share (`phantom train stage1/stage2 --resume`): a checkpoint
//! written aside and renamed, read back or refused with the reason, and `metrics.jsonl` cut
//! back to the lines logged before it.
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use serde::de::DeserializeOwned;

/// `path` with `.tmp` appended to its file name.
fn aside(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Writes `text` to `path` through a file beside it and a rename: an interruption mid-write
/// leaves the previous file whole.
pub(crate) fn write_atomic(path: &Path, text: &str) -> anyhow::Result<()> {
    let tmp = aside(path);
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
    Ok(())
}

/// The checkpoint `--resume` continues from: `what` (e.g. "Stage I") at `path`, refused when
/// there is none, when it does not parse, or when `settings_of` it is not `settings` (both
/// printed, so the difference can be seen).
pub(crate) fn read_checkpoint<T: DeserializeOwned>(
    path: &Path,
    what: &str,
    settings: &str,
    settings_of: impl Fn(&T) -> &str,
) -> anyhow::Result<T> {
    let text = std::fs::read_to_string(path).with_context(|| {
        format!(
            "--resume: no checkpoint to resume from at {}",
            path.display()
        )
    })?;
    let c: T = serde_json::from_str(&text)
        .with_context(|| format!("--resume: {} is not a {what} checkpoint", path.display()))?;
    if settings_of(&c) != settings {
        anyhow::bail!(
            "--resume: {} was written by a run with other settings:\n  it: {}\n  now: {settings}",
            path.display(),
            settings_of(&c)
        );
    }
    Ok(c)
}

/// `metrics.jsonl` for a run whose lines count `key` (iteration, epoch) from `first`: new, or,
/// when resuming, the lines before `first` kept (an interrupted run may have logged past its
/// last checkpoint) and the rest appended.
pub(crate) fn open_metrics(path: &Path, key: &str, first: usize) -> anyhow::Result<std::fs::File> {
    if first == 0 {
        return Ok(std::fs::File::create(path)?);
    }
    let kept: String = std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .filter(|l| {
            serde_json::from_str::<serde_json::Value>(l)
                .ok()
                .and_then(|v| v[key].as_u64())
                .is_some_and(|i| (i as usize) < first)
        })
        .map(|l| format!("{l}\n"))
        .collect();
    write_atomic(path, &kept)?;
    Ok(std::fs::OpenOptions::new().append(true).open(path)?)
}
