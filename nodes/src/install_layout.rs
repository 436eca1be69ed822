//! Where an installed node finds its default params and models (the ament prefix).
//!
//! `deploy/install.sh` puts executables in `PREFIX/lib/phantom/` and data in
//! `PREFIX/share/phantom/{params,models}`, as `ros2 run` and colcon expect. A node finds its
//! share folder next to its own executable, then through `AMENT_PREFIX_PATH`, then falls back to
//! the source tree (running from `cargo run`).
use std::path::{Path, PathBuf};

/// The package's share folders to search, most specific first.
pub fn share_dirs() -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    if let Ok(exe) = std::env::current_exe() {
        // PREFIX/lib/phantom/<exe> → PREFIX/share/phantom
        if let Some(prefix) = exe.parent().and_then(Path::parent).and_then(Path::parent) {
            dirs.push(prefix.join("share/phantom"));
        }
    }
    if let Ok(paths) = std::env::var("AMENT_PREFIX_PATH") {
        dirs.extend(std::env::split_paths(&paths).map(|p| p.join("share/phantom")));
    }
    dirs.push(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".."));
    dirs.retain(|d| d.is_dir());
    dirs
}

/// The package's own file `sub/name` (e.g. `params/under_canopy.yaml`) in the first share
/// folder that has it. Unlike [`resolve`], never a file of that name in the working directory:
/// this is the package's default, not the user's.
pub fn package_file(sub: &str, name: &str) -> Option<PathBuf> {
    share_dirs()
        .into_iter()
        .map(|d| d.join(sub).join(name))
        .find(|c| c.is_file())
}

/// Resolves `path`: absolute or existing relative paths as they are, else `sub/path` under the
/// first share folder that has it.
pub fn resolve(path: &str, sub: &str) -> Option<PathBuf> {
    let p = PathBuf::from(path);
    if p.is_absolute() || p.exists() {
        return Some(p);
    }
    share_dirs()
        .into_iter()
        .map(|d| d.join(sub).join(path))
        .find(|c| c.exists())
}
