//! Runs N control cycles of the under-canopy pipeline in process, for instruction counting:
//! decode a 20,000-point Livox cloud from CDR (what the subscription does), build the grid,
//! run encoder + decoder and the safety filter. The models are the 3 × 64 × 64 fixture
//! (the grid's default size, 12288-256-256-8 encoder, known weights), or with `--bundled` the
//! bundled `models/under_canopy` with `params/under_canopy.yaml` (3 × 24 × 24), loaded as the
//! node loads them; `--bundled DIR` loads another model folder (`models/phantom`, a path) with
//! the same params.
//!
//!   cargo build --release -p phantom --example cycles
//!   valgrind --tool=callgrind --callgrind-out-file=/dev/null target/release/examples/cycles 0
//!   valgrind --tool=callgrind --callgrind-out-file=/dev/null target/release/examples/cycles 20
//!
//! The difference of the two totals over 20 is the cost of one cycle without the setup
//! (model building and loading, cloud generation). `deploy/qemu/count_insns.sh` does the same
//! for the aarch64 build under qemu-aarch64. Prints a checksum so nothing is optimized out.
#[path = "../benches/common/bench_cloud.rs"]
mod bench_cloud;

use std::hint::black_box;
use std::path::PathBuf;

use phantom::grid_policy_node::configure;
use phantom::ros_args::RosArgs;
use phantom_msgs::{PointCloud2, RosMessage};
use phantom_pipelines::grid_policy::{GridPolicyPipeline, GridPolicySettings};
use phantom_policy::fixtures::{Fixture, FixtureSizes};
use phantom_policy::{Policy, Task, Variant};

fn main() -> anyhow::Result<()> {
    let n: u64 = match std::env::args().nth(1) {
        Some(s) => s
            .parse()
            .map_err(|e| anyhow::anyhow!("cycle count {s:?}: {e}"))?,
        None => 100,
    };
    // The same cloud and models as nodes/benches/cycle.rs.
    let cloud = bench_cloud::bench_cloud();
    let payload = cloud.to_cdr()?;
    let argv: Vec<String> = std::env::args().collect();
    let bundled = argv.iter().position(|a| a == "--bundled");
    let (settings, policy) = if let Some(at) = bundled {
        let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
        let file = repo.join("params/under_canopy.yaml");
        let args = RosArgs::parse(
            ["--ros-args", "--params-file"]
                .map(String::from)
                .into_iter()
                .chain([file.display().to_string()]),
        )?;
        let dir = argv
            .get(at + 1)
            .map_or_else(|| repo.join("models/under_canopy"), PathBuf::from);
        // As the node configures itself: its params, then what the model states about itself
        // (grid size, bands, variant).
        let configured = configure(
            Task::UNDER_CANOPY,
            "under_canopy",
            &args,
            Some(&dir.display().to_string()),
        )?;
        let settings = configured.params.pipeline_settings();
        let config = settings.policy_config(Task::UNDER_CANOPY)?;
        let policy = Policy::load(
            &configured.model_dir.join("encoder.onnx"),
            &configured.model_dir.join("decoder.onnx"),
            &config,
        )?;
        (settings, policy)
    } else {
        let fixture = Fixture::new(Variant::Lpc, false, &FixtureSizes::realistic(), 7);
        let settings = GridPolicySettings::default();
        let config = settings.policy_config(Task::UNDER_CANOPY)?;
        let policy =
            Policy::from_bytes(&fixture.encoder_bytes(), &fixture.decoder_bytes(), &config)?;
        (settings, policy)
    };
    let mut pipeline = GridPolicyPipeline::new(&settings, Task::UNDER_CANOPY, policy)?;
    let mut t_ns = 10_000_000_000u64;
    let mut sum = 0.0f64;
    for _ in 0..n {
        let msg = PointCloud2::from_cdr(black_box(&payload))?;
        pipeline.on_cloud(&msg, t_ns)?;
        let (cycle, err) = pipeline.tick(t_ns);
        if let Some(e) = err {
            return Err(e.into());
        }
        // The policy's output, not the command: with no odometry the safety filter holds the
        // command at zero, while the networks still run every cycle.
        let out = cycle
            .policy
            .ok_or_else(|| anyhow::anyhow!("the policy did not run ({:?})", cycle.status))?;
        sum += f64::from(out.v_m_s + out.omega_rad_s);
        t_ns += 100_000_000;
    }
    println!("{n} cycles, checksum {sum:.6}");
    Ok(())
}
