//! ONNX export through `phantom_policy::export`, with the metadata contract the nodes check.
//! The observation layout/units strings come from `phantom_policy::ObservationSpec`, as the
//! nodes' (`GridPolicySettings::policy_config`, `WaypointPolicySettings::policy_config`).
use std::path::Path;

use phantom_policy::{export, GridGeometry, ModelContract, ObservationSpec, Role, Task, Variant};

use crate::controller::Controller;
use crate::nn::Net;

/// Control rate every model is trained at, Hz.
pub const CONTROL_RATE_HZ: f32 = 10.0;

/// The observation part of a task's contract: (obs_dim, layout, units, grid), from
/// [`ObservationSpec`], the definition the nodes check against.
pub fn obs_contract(
    task: Task,
    conditioned: bool,
    grid: Option<GridGeometry>,
) -> (usize, String, String, Option<GridGeometry>) {
    let grid = task.has_grid().then(|| {
        grid.unwrap_or(GridGeometry {
            resolution_m: 0.125,
            cells_x: 24,
            cells_y: 24,
            channels: 3,
        })
    });
    let spec = ObservationSpec::new(
        task,
        grid.as_ref().unwrap_or(&GridGeometry::NONE),
        conditioned,
    );
    (spec.len, spec.layout, spec.units, grid)
}

/// The training grid's origin and bands, for a model whose grid is the training grid's size.
fn training_frame_of(grid: Option<GridGeometry>) -> Option<phantom_policy::GridFrame> {
    let training = crate::tasks::training_grid();
    (grid == Some(crate::tasks::grid_geometry(&training)))
        .then(|| crate::tasks::grid_frame(&training))
}

/// The decoder's contract.
pub fn decoder_contract(c: &Controller) -> ModelContract {
    ModelContract {
        role: Role::Decoder,
        variant: c.variant.contract(),
        conditioned: c.conditioned,
        task: None,
        obs_dim: None,
        obs_layout: None,
        obs_units: None,
        latent_dim: Some(c.latent_dim),
        codebook_size: (c.variant.contract() == Variant::VqLpc).then(|| c.codebook_size()),
        action_scale: Some(c.action_scale),
        control_rate_hz: CONTROL_RATE_HZ,
        grid: None,
        grid_frame: None,
    }
}

/// Writes `decoder.onnx` (codebook included for VQ-LPC).
pub fn write_decoder(c: &Controller, path: &Path) -> std::io::Result<()> {
    let cb = (c.variant.contract() == Variant::VqLpc).then_some(c.codebook.as_slice());
    export::write(
        &export::decoder(&c.decoder.to_mlp(), cb, &decoder_contract(c)),
        path,
    )
}

/// The Stage II encoder's contract.
pub fn encoder_contract(c: &Controller, task: Task, grid: Option<GridGeometry>) -> ModelContract {
    let (obs_dim, layout, units, grid) = obs_contract(task, c.conditioned, grid);
    ModelContract {
        role: Role::Encoder,
        variant: c.variant.contract(),
        conditioned: c.conditioned,
        task: Some(task),
        obs_dim: Some(obs_dim),
        obs_layout: Some(layout),
        obs_units: Some(units),
        latent_dim: Some(c.latent_dim),
        codebook_size: (c.variant.contract() == Variant::VqLpc).then(|| c.codebook_size()),
        action_scale: None,
        control_rate_hz: CONTROL_RATE_HZ,
        grid_frame: training_frame_of(grid),
        grid,
    }
}

/// Writes `encoder.onnx`: the actor's mean (LPC) or logits (VQ-LPC) head with the observation
/// normalisation baked into its first layer.
pub fn write_encoder(actor: &Net, contract: &ModelContract, path: &Path) -> std::io::Result<()> {
    export::write(&export::encoder(&actor.to_mlp(), contract), path)
}

/// The direct baseline's single-file contract.
pub fn direct_contract(
    task: Task,
    grid: Option<GridGeometry>,
    action_scale: [f32; 2],
) -> ModelContract {
    let (obs_dim, layout, units, grid) = obs_contract(task, false, grid);
    ModelContract {
        role: Role::Policy,
        variant: Variant::Direct,
        conditioned: false,
        task: Some(task),
        obs_dim: Some(obs_dim),
        obs_layout: Some(layout),
        obs_units: Some(units),
        latent_dim: None,
        codebook_size: None,
        action_scale: Some(action_scale),
        control_rate_hz: CONTROL_RATE_HZ,
        grid_frame: training_frame_of(grid),
        grid,
    }
}

/// Writes a direct policy as `policy.onnx`.
pub fn write_direct(actor: &Net, contract: &ModelContract, path: &Path) -> std::io::Result<()> {
    export::write(&export::direct_policy(&actor.to_mlp(), contract), path)
}
