//! What a node's model says about itself becomes the node's setting, unless a parameter sets
//! it; a parameter that contradicts the model is an error naming both values.
//!
//! A model is trained with one variant, conditioning, grid geometry and set of height bands
//! (its `metadata_props`, `phantom_policy::keys`). A node built for another grid would feed it
//! an observation it has never seen, so those settings belong to the model: `-p model_dir:=X`
//! alone switches between models trained on different grids. A user who does set one (to
//! assert what the robot must run) gets an error at start-up when the model disagrees.
use std::fmt::Display;
use std::path::Path;

use phantom_policy::{ModelContract, Variant};

use crate::grid_policy_node::GridPolicyNodeParams;
use crate::params::Layered;

/// A parameter contradicts the model the node loads.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "parameter `{param}` is {configured}, but the model in {dir} was trained with {model} \
     ({key}); leave `{param}` unset to take the model's value"
)]
pub struct ModelParamConflict {
    /// The parameter's dotted name.
    pub param: String,
    /// Its value.
    pub configured: String,
    /// The model's value.
    pub model: String,
    /// The model's metadata key.
    pub key: &'static str,
    /// The model folder.
    pub dir: String,
}

/// The parameters' name for a variant.
pub fn variant_param(v: Variant) -> &'static str {
    match v {
        Variant::Lpc => "lpc",
        Variant::VqLpc => "vq-lpc",
        Variant::Direct => "direct",
    }
}

/// Takes one value from the model unless the layers set it; then they must agree.
struct Adopter<'a, T> {
    layered: &'a Layered<T>,
    dir: &'a Path,
}

impl<T> Adopter<'_, T> {
    fn adopt<V: PartialEq + Display>(
        &self,
        param: &str,
        value: &mut V,
        model: V,
        key: &'static str,
        same: impl Fn(&V, &V) -> bool,
    ) -> Result<(), ModelParamConflict> {
        if self.layered.is_set(param) {
            if !same(value, &model) {
                return Err(ModelParamConflict {
                    param: param.to_owned(),
                    configured: value.to_string(),
                    model: model.to_string(),
                    key,
                    dir: self.dir.display().to_string(),
                });
            }
        } else {
            *value = model;
        }
        Ok(())
    }
}

/// Bands as the parameters write them.
struct Bands(Vec<[f64; 2]>);

impl Display for Bands {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let parts: Vec<String> = self.0.iter().map(|[a, b]| format!("[{a}, {b}]")).collect();
        write!(f, "[{}]", parts.join(", "))
    }
}

impl PartialEq for Bands {
    fn eq(&self, other: &Self) -> bool {
        self.0 == other.0
    }
}

/// Metres as the model file states them (f32 text), as the f64 the grid settings hold: the
/// decimal the trainer wrote, not the f32's binary expansion.
fn metres(x: f32) -> f64 {
    x.to_string().parse().unwrap_or(f64::from(x))
}

fn close(a: &f64, b: &f64) -> bool {
    (a - b).abs() <= 1e-6 * a.abs().max(b.abs()).max(1.0)
}

/// Applies the encoder's contract to a grid-policy node's parameters.
pub fn adopt_grid_policy(
    layered: &mut Layered<GridPolicyNodeParams>,
    contract: &ModelContract,
    dir: &Path,
) -> Result<(), ModelParamConflict> {
    let mut p = layered.settings.clone();
    let a = Adopter {
        layered: &*layered,
        dir,
    };
    let mut variant = p.variant.clone();
    a.adopt(
        "variant",
        &mut variant,
        variant_param(contract.variant).to_owned(),
        phantom_policy::keys::VARIANT,
        |x, y| x == y,
    )?;
    p.variant = variant;
    a.adopt(
        "conditioned",
        &mut p.conditioned,
        contract.conditioned,
        phantom_policy::keys::CONDITIONED,
        |x, y| x == y,
    )?;
    if let Some(g) = contract.grid {
        use phantom_policy::keys;
        a.adopt(
            "grid.resolution_m",
            &mut p.grid.resolution_m,
            metres(g.resolution_m),
            keys::GRID_RESOLUTION_M,
            close,
        )?;
        a.adopt(
            "grid.cells_x",
            &mut p.grid.cells_x,
            g.cells_x,
            keys::GRID_CELLS_X,
            |x, y| x == y,
        )?;
        a.adopt(
            "grid.cells_y",
            &mut p.grid.cells_y,
            g.cells_y,
            keys::GRID_CELLS_Y,
            |x, y| x == y,
        )?;
        if let Some(f) = &contract.grid_frame {
            a.adopt(
                "grid.origin_x_m",
                &mut p.grid.origin_x_m,
                f.origin_x_m,
                keys::GRID_ORIGIN_X_M,
                close,
            )?;
            a.adopt(
                "grid.origin_y_m",
                &mut p.grid.origin_y_m,
                f.origin_y_m,
                keys::GRID_ORIGIN_Y_M,
                close,
            )?;
            let mut bands = Bands(p.grid.height_bands_m.clone());
            a.adopt(
                "grid.height_bands_m",
                &mut bands,
                Bands(f.height_bands_m.clone()),
                keys::GRID_HEIGHT_BANDS_M,
                |x, y| x == y,
            )?;
            p.grid.height_bands_m = bands.0;
        }
    }
    layered.settings = p;
    Ok(())
}

/// Applies the encoder's contract to the waypoint node's variant and conditioning.
pub fn adopt_variant<T>(
    layered: &Layered<T>,
    variant: &mut String,
    conditioned: &mut bool,
    contract: &ModelContract,
    dir: &Path,
) -> Result<(), ModelParamConflict> {
    let a = Adopter { layered, dir };
    a.adopt(
        "variant",
        variant,
        variant_param(contract.variant).to_owned(),
        phantom_policy::keys::VARIANT,
        |x, y| x == y,
    )?;
    a.adopt(
        "conditioned",
        conditioned,
        contract.conditioned,
        phantom_policy::keys::CONDITIONED,
        |x, y| x == y,
    )
}
