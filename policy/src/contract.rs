//! The model contract: what a model file says about itself (`metadata_props`, see [`crate::keys`])
//! and the check of that against what the node is configured for.
//!
//! Parsing is strict (a present key with a bad value is an error) and role-aware (a key a role
//! must carry is required; see the table in [`crate::keys`]). The check names the first field
//! that differs, with both values, so a wrong model on the robot says why it was refused.

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

use crate::error::ContractError;
use crate::keys;
use crate::task::Task;

/// Which part of the pipeline a file is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Stage II perception encoder: observation → latent head.
    Encoder,
    /// Stage I decoder (frozen): latent (+ last action) → action.
    Decoder,
    /// Single-file policy (Isaac Lab export): `obs` → `actions`.
    Policy,
}

/// The latent action space.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// Continuous latent; the encoder's Gaussian head mean is decoded.
    Lpc,
    /// Discrete latent; the argmax codeword is decoded.
    VqLpc,
    /// No pre-trained decoder: the policy outputs the action itself.
    Direct,
}

macro_rules! text_enum {
    ($t:ty, $($v:ident => $s:literal),+) => {
        impl $t {
            /// The metadata spelling.
            pub fn as_str(self) -> &'static str {
                match self { $(Self::$v => $s),+ }
            }
        }
        impl fmt::Display for $t {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.as_str())
            }
        }
        impl FromStr for $t {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                match s {
                    $($s => Ok(Self::$v),)+
                    _ => Err(concat!("one of:", $(" ", $s),+).to_string()),
                }
            }
        }
    };
}
text_enum!(Role, Encoder => "encoder", Decoder => "decoder", Policy => "policy");
text_enum!(Variant, Lpc => "lpc", VqLpc => "vq-lpc", Direct => "direct");

/// Occupancy-grid geometry an encoder was trained on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridGeometry {
    /// Cell edge, metres.
    pub resolution_m: f32,
    /// Cells along x (forward).
    pub cells_x: u32,
    /// Cells along y (left).
    pub cells_y: u32,
    /// Channels (height bands).
    pub channels: u32,
}

impl GridGeometry {
    /// No grid (the waypoint task's observation has none).
    pub const NONE: GridGeometry = GridGeometry {
        resolution_m: 0.0,
        cells_x: 0,
        cells_y: 0,
        channels: 0,
    };

    /// Number of floats the grid contributes to the observation.
    pub fn len(&self) -> usize {
        self.cells_x as usize * self.cells_y as usize * self.channels as usize
    }

    /// True when the grid has no cells.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Where a grid model's grid lies and which heights its channels see: what a node must build
/// besides the grid's size ([`GridGeometry`]).
#[derive(Debug, Clone, PartialEq)]
pub struct GridFrame {
    /// x of the grid's corner in the levelled base_link frame, m.
    pub origin_x_m: f64,
    /// y of the grid's corner, m.
    pub origin_y_m: f64,
    /// Height band `[z_min, z_max)` of each channel, m.
    pub height_bands_m: Vec<[f64; 2]>,
}

impl GridFrame {
    /// The bands as the metadata writes them: `z0:z1,z0:z1,...`.
    pub fn bands_text(&self) -> String {
        self.height_bands_m
            .iter()
            .map(|[a, b]| format!("{a}:{b}"))
            .collect::<Vec<_>>()
            .join(",")
    }

    fn parse_bands(text: &str) -> Option<Vec<[f64; 2]>> {
        text.split(',')
            .map(|band| {
                let (a, b) = band.split_once(':')?;
                let (a, b): (f64, f64) = (a.trim().parse().ok()?, b.trim().parse().ok()?);
                (a.is_finite() && b.is_finite() && a < b).then_some([a, b])
            })
            .collect()
    }
}

/// What one model file states about itself. Fields a role does not carry are `None`.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelContract {
    /// Encoder, decoder or single-file policy.
    pub role: Role,
    /// Latent action space.
    pub variant: Variant,
    /// Decoder takes the last action.
    pub conditioned: bool,
    /// Task (encoder, policy).
    pub task: Option<Task>,
    /// Observation length (encoder, policy).
    pub obs_dim: Option<usize>,
    /// Observation layout, verbatim (encoder, policy).
    pub obs_layout: Option<String>,
    /// Observation units, verbatim (encoder, policy).
    pub obs_units: Option<String>,
    /// Latent size M, or codeword size D for VQ-LPC (encoder, decoder).
    pub latent_dim: Option<usize>,
    /// Number of codewords K (VQ-LPC encoder and decoder).
    pub codebook_size: Option<usize>,
    /// (s_v, s_ω): physical action = raw ⊙ scale (decoder, policy).
    pub action_scale: Option<[f32; 2]>,
    /// Training control rate, Hz.
    pub control_rate_hz: f32,
    /// Grid geometry, when the observation contains a grid (encoder, policy).
    pub grid: Option<GridGeometry>,
    /// The grid's origin and height bands (grid models written since these keys exist).
    pub grid_frame: Option<GridFrame>,
}

fn parse<T: FromStr>(
    map: &BTreeMap<String, String>,
    key: &'static str,
    expected: &str,
) -> Result<Option<T>, ContractError> {
    match map.get(key) {
        None => Ok(None),
        Some(v) => v
            .trim()
            .parse::<T>()
            .map(Some)
            .map_err(|_| ContractError::BadValue {
                key,
                value: v.clone(),
                expected: expected.to_string(),
            }),
    }
}

fn parse_enum<T: FromStr<Err = String>>(
    map: &BTreeMap<String, String>,
    key: &'static str,
) -> Result<Option<T>, ContractError> {
    match map.get(key) {
        None => Ok(None),
        Some(v) => v
            .trim()
            .parse::<T>()
            .map(Some)
            .map_err(|expected| ContractError::BadValue {
                key,
                value: v.clone(),
                expected,
            }),
    }
}

fn require<T>(v: Option<T>, key: &'static str, role: Role) -> Result<T, ContractError> {
    v.ok_or(ContractError::MissingKey { key, role })
}

fn parse_scale(map: &BTreeMap<String, String>) -> Result<Option<[f32; 2]>, ContractError> {
    let Some(v) = map.get(keys::ACTION_SCALE) else {
        return Ok(None);
    };
    let bad = || ContractError::BadValue {
        key: keys::ACTION_SCALE,
        value: v.clone(),
        expected: "two finite numbers `s_v,s_omega`".to_string(),
    };
    let parts: Vec<&str> = v.split(',').map(str::trim).collect();
    if parts.len() != 2 {
        return Err(bad());
    }
    let s_v: f32 = parts[0].parse().map_err(|_| bad())?;
    let s_w: f32 = parts[1].parse().map_err(|_| bad())?;
    if !(s_v.is_finite() && s_w.is_finite()) {
        return Err(bad());
    }
    Ok(Some([s_v, s_w]))
}

fn parse_grid_frame(
    map: &BTreeMap<String, String>,
    role: Role,
) -> Result<Option<GridFrame>, ContractError> {
    let x = parse::<f64>(map, keys::GRID_ORIGIN_X_M, "a number of metres")?;
    let y = parse::<f64>(map, keys::GRID_ORIGIN_Y_M, "a number of metres")?;
    let bands = match map.get(keys::GRID_HEIGHT_BANDS_M) {
        None => None,
        Some(v) => Some(
            GridFrame::parse_bands(v).ok_or_else(|| ContractError::BadValue {
                key: keys::GRID_HEIGHT_BANDS_M,
                value: v.clone(),
                expected: "bands `z_min:z_max,...` in metres, each z_min < z_max".to_string(),
            })?,
        ),
    };
    match (x, y, bands) {
        (None, None, None) => Ok(None),
        (Some(origin_x_m), Some(origin_y_m), Some(height_bands_m)) => {
            if !(origin_x_m.is_finite() && origin_y_m.is_finite()) {
                return Err(ContractError::BadValue {
                    key: keys::GRID_ORIGIN_X_M,
                    value: format!("{origin_x_m}, {origin_y_m}"),
                    expected: "finite metres".to_string(),
                });
            }
            Ok(Some(GridFrame {
                origin_x_m,
                origin_y_m,
                height_bands_m,
            }))
        }
        (x, y, _) => Err(ContractError::MissingKey {
            key: if x.is_none() {
                keys::GRID_ORIGIN_X_M
            } else if y.is_none() {
                keys::GRID_ORIGIN_Y_M
            } else {
                keys::GRID_HEIGHT_BANDS_M
            },
            role,
        }),
    }
}

impl ModelContract {
    /// Reads the contract from `metadata_props` entries (key, value).
    pub fn from_metadata<'a>(
        entries: impl IntoIterator<Item = (&'a str, &'a str)>,
    ) -> Result<Self, ContractError> {
        let map: BTreeMap<String, String> = entries
            .into_iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        let version: Option<u32> = parse(&map, keys::CONTRACT_VERSION, "an integer")?;
        match version {
            None => return Err(ContractError::NoContract),
            Some(v) if v != keys::CONTRACT_VERSION_VALUE => {
                return Err(ContractError::Version {
                    found: v,
                    supported: keys::CONTRACT_VERSION_VALUE,
                })
            }
            Some(_) => {}
        }
        let role: Role = parse_enum(&map, keys::ROLE)?.ok_or(ContractError::MissingKey {
            key: keys::ROLE,
            role: Role::Policy,
        })?;
        let variant: Variant = require(parse_enum(&map, keys::VARIANT)?, keys::VARIANT, role)?;
        let conditioned: bool = require(
            parse(&map, keys::CONDITIONED, "true | false")?,
            keys::CONDITIONED,
            role,
        )?;
        let control_rate_hz: f32 = require(
            parse(&map, keys::CONTROL_RATE_HZ, "a number of Hz")?,
            keys::CONTROL_RATE_HZ,
            role,
        )?;
        if !(control_rate_hz.is_finite() && control_rate_hz > 0.0) {
            return Err(ContractError::BadValue {
                key: keys::CONTROL_RATE_HZ,
                value: control_rate_hz.to_string(),
                expected: "a positive number of Hz".to_string(),
            });
        }
        let task = parse_enum(&map, keys::TASK)?;
        let obs_dim = parse(&map, keys::OBS_DIM, "a positive integer")?;
        let obs_layout = map.get(keys::OBS_LAYOUT).cloned();
        let obs_units = map.get(keys::OBS_UNITS).cloned();
        let latent_dim = parse(&map, keys::LATENT_DIM, "a positive integer")?;
        let codebook_size = parse(&map, keys::CODEBOOK_SIZE, "a positive integer")?;
        let action_scale = parse_scale(&map)?;
        let grid_parts = (
            parse::<f32>(&map, keys::GRID_RESOLUTION_M, "a number of metres")?,
            parse::<u32>(&map, keys::GRID_CELLS_X, "a positive integer")?,
            parse::<u32>(&map, keys::GRID_CELLS_Y, "a positive integer")?,
            parse::<u32>(&map, keys::GRID_CHANNELS, "a positive integer")?,
        );
        let grid = match grid_parts {
            (None, None, None, None) => None,
            (Some(resolution_m), Some(cells_x), Some(cells_y), Some(channels)) => {
                Some(GridGeometry {
                    resolution_m,
                    cells_x,
                    cells_y,
                    channels,
                })
            }
            (r, x, y, _) => {
                let missing = if r.is_none() {
                    keys::GRID_RESOLUTION_M
                } else if x.is_none() {
                    keys::GRID_CELLS_X
                } else if y.is_none() {
                    keys::GRID_CELLS_Y
                } else {
                    keys::GRID_CHANNELS
                };
                return Err(ContractError::MissingKey { key: missing, role });
            }
        };

        let grid_frame = parse_grid_frame(&map, role)?;
        if let (Some(g), Some(f)) = (&grid, &grid_frame) {
            if f.height_bands_m.len() != g.channels as usize {
                return Err(ContractError::BadValue {
                    key: keys::GRID_HEIGHT_BANDS_M,
                    value: f.bands_text(),
                    expected: format!("{} bands, one per grid channel", g.channels),
                });
            }
        }
        let c = ModelContract {
            role,
            variant,
            conditioned,
            task,
            obs_dim,
            obs_layout,
            obs_units,
            latent_dim,
            codebook_size,
            action_scale,
            control_rate_hz,
            grid,
            grid_frame,
        };
        c.require_role_keys()?;
        Ok(c)
    }

    fn require_role_keys(&self) -> Result<(), ContractError> {
        let role = self.role;
        let has_obs = matches!(role, Role::Encoder | Role::Policy);
        let has_latent = matches!(role, Role::Encoder | Role::Decoder);
        let miss = |key| Err(ContractError::MissingKey { key, role });
        if has_obs {
            if self.task.is_none() {
                return miss(keys::TASK);
            }
            if self.obs_dim.is_none() {
                return miss(keys::OBS_DIM);
            }
            if self.obs_layout.is_none() {
                return miss(keys::OBS_LAYOUT);
            }
            if self.obs_units.is_none() {
                return miss(keys::OBS_UNITS);
            }
        }
        if has_latent && self.latent_dim.is_none() {
            return miss(keys::LATENT_DIM);
        }
        if has_latent && self.variant == Variant::VqLpc && self.codebook_size.is_none() {
            return miss(keys::CODEBOOK_SIZE);
        }
        if matches!(role, Role::Decoder | Role::Policy) && self.action_scale.is_none() {
            return miss(keys::ACTION_SCALE);
        }
        // A latent model with `direct`, or a single file claiming a latent space, would be run
        // with the wrong graph; refuse it here rather than fail on a tensor name later.
        let variant_ok = match role {
            Role::Policy => self.variant == Variant::Direct,
            Role::Encoder | Role::Decoder => self.variant != Variant::Direct,
        };
        if !variant_ok {
            return Err(ContractError::BadValue {
                key: keys::VARIANT,
                value: self.variant.to_string(),
                expected: match role {
                    Role::Policy => "direct (a single-file policy)".to_string(),
                    _ => "lpc | vq-lpc (an encoder or decoder file)".to_string(),
                },
            });
        }
        Ok(())
    }

    /// The `metadata_props` entries for this contract, in key order; what export writes.
    pub fn to_metadata(&self) -> Vec<(String, String)> {
        let mut m: Vec<(&str, String)> = vec![
            (
                keys::CONTRACT_VERSION,
                keys::CONTRACT_VERSION_VALUE.to_string(),
            ),
            (keys::ROLE, self.role.to_string()),
            (keys::VARIANT, self.variant.to_string()),
            (keys::CONDITIONED, self.conditioned.to_string()),
            (keys::CONTROL_RATE_HZ, self.control_rate_hz.to_string()),
        ];
        if let Some(t) = self.task {
            m.push((keys::TASK, t.to_string()));
        }
        if let Some(d) = self.obs_dim {
            m.push((keys::OBS_DIM, d.to_string()));
        }
        if let Some(s) = &self.obs_layout {
            m.push((keys::OBS_LAYOUT, s.clone()));
        }
        if let Some(s) = &self.obs_units {
            m.push((keys::OBS_UNITS, s.clone()));
        }
        if let Some(d) = self.latent_dim {
            m.push((keys::LATENT_DIM, d.to_string()));
        }
        if let Some(k) = self.codebook_size {
            m.push((keys::CODEBOOK_SIZE, k.to_string()));
        }
        if let Some([a, b]) = self.action_scale {
            m.push((keys::ACTION_SCALE, format!("{a},{b}")));
        }
        if let Some(g) = self.grid {
            m.push((keys::GRID_RESOLUTION_M, g.resolution_m.to_string()));
            m.push((keys::GRID_CELLS_X, g.cells_x.to_string()));
            m.push((keys::GRID_CELLS_Y, g.cells_y.to_string()));
            m.push((keys::GRID_CHANNELS, g.channels.to_string()));
        }
        if let Some(f) = &self.grid_frame {
            m.push((keys::GRID_ORIGIN_X_M, f.origin_x_m.to_string()));
            m.push((keys::GRID_ORIGIN_Y_M, f.origin_y_m.to_string()));
            m.push((keys::GRID_HEIGHT_BANDS_M, f.bands_text()));
        }
        m.sort_by(|a, b| a.0.cmp(b.0));
        m.into_iter().map(|(k, v)| (k.to_string(), v)).collect()
    }
}

/// What the node expects of its models, filled from its parameters. `None` means "take the
/// model's value" (the node then reads it from [`crate::Policy::control_rate_hz`] etc.).
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyConfig {
    /// The node's task.
    pub task: Task,
    /// Latent action space the node was configured for.
    pub variant: Variant,
    /// Whether the node feeds the last action to the decoder.
    pub conditioned: bool,
    /// Length of the observation the node's observation builder produces.
    pub obs_dim: usize,
    /// The observation builder's layout string.
    pub obs_layout: String,
    /// The observation builder's units string.
    pub obs_units: String,
    /// The node's occupancy-grid geometry, if its observation has a grid.
    pub grid: Option<GridGeometry>,
    /// The node's grid origin and height bands; checked against a model that states them.
    pub grid_frame: Option<GridFrame>,
    /// Required control rate, Hz; `None` accepts the model's.
    pub control_rate_hz: Option<f32>,
    /// Required action scale; `None` accepts the model's.
    pub action_scale: Option<[f32; 2]>,
}

impl PolicyConfig {
    /// The contract of the waypoint task's models: the waypoint (and the last action when
    /// `conditioned`) in, no grid; the control rate and action scale are the model's.
    pub fn waypoint(variant: Variant, conditioned: bool) -> Self {
        let obs = crate::ObservationSpec::new(Task::WAYPOINT, &GridGeometry::NONE, conditioned);
        PolicyConfig {
            task: Task::WAYPOINT,
            variant,
            conditioned,
            obs_dim: obs.len,
            obs_layout: obs.layout,
            obs_units: obs.units,
            grid: None,
            grid_frame: None,
            control_rate_hz: None,
            action_scale: None,
        }
    }
}

impl Default for PolicyConfig {
    /// The under-canopy node's defaults: 3 height bands × 64 × 64 cells at 5 cm, LPC, 10 Hz.
    fn default() -> Self {
        let grid = GridGeometry {
            resolution_m: 0.05,
            cells_x: 64,
            cells_y: 64,
            channels: 3,
        };
        PolicyConfig {
            task: Task::UNDER_CANOPY,
            variant: Variant::Lpc,
            conditioned: false,
            obs_dim: grid.len(),
            obs_layout: "grid[3x64x64]".to_string(),
            obs_units: "grid:occupancy_0_1".to_string(),
            grid: Some(grid),
            grid_frame: None,
            control_rate_hz: None,
            action_scale: None,
        }
    }
}

fn mismatch(
    field: &'static str,
    model: impl fmt::Display,
    configured: impl fmt::Display,
) -> ContractError {
    ContractError::Mismatch {
        field,
        model: model.to_string(),
        configured: configured.to_string(),
    }
}

fn opt<T: fmt::Debug>(v: &Option<T>) -> String {
    match v {
        Some(v) => format!("{v:?}"),
        None => "none".to_string(),
    }
}

/// Rates and scales are written as decimal text; compare them with a relative tolerance so a
/// `10` in YAML equals a `10.0` in the file.
fn close(a: f32, b: f32) -> bool {
    (a - b).abs() <= 1e-6 * a.abs().max(b.abs()).max(1.0)
}

impl PolicyConfig {
    /// Checks one file's contract against this configuration; the first differing field wins.
    pub fn check(&self, c: &ModelContract) -> Result<(), ContractError> {
        let expected_variant = match c.role {
            Role::Policy => Variant::Direct,
            _ => self.variant,
        };
        if c.variant != expected_variant {
            return Err(mismatch(keys::VARIANT, c.variant, self.variant));
        }
        if c.variant != Variant::Direct && c.conditioned != self.conditioned {
            return Err(mismatch(keys::CONDITIONED, c.conditioned, self.conditioned));
        }
        if let Some(t) = c.task {
            if t != self.task {
                return Err(mismatch(keys::TASK, t, self.task));
            }
        }
        if let Some(d) = c.obs_dim {
            if d != self.obs_dim {
                return Err(mismatch(keys::OBS_DIM, d, self.obs_dim));
            }
        }
        if let Some(s) = &c.obs_layout {
            if *s != self.obs_layout {
                return Err(mismatch(keys::OBS_LAYOUT, s, &self.obs_layout));
            }
        }
        if let Some(s) = &c.obs_units {
            if *s != self.obs_units {
                return Err(mismatch(keys::OBS_UNITS, s, &self.obs_units));
            }
        }
        if matches!(c.role, Role::Encoder | Role::Policy) {
            match (c.grid, self.grid) {
                (None, None) => {}
                (Some(m), Some(g)) => {
                    if !close(m.resolution_m, g.resolution_m) {
                        return Err(mismatch(
                            keys::GRID_RESOLUTION_M,
                            m.resolution_m,
                            g.resolution_m,
                        ));
                    }
                    if m.cells_x != g.cells_x {
                        return Err(mismatch(keys::GRID_CELLS_X, m.cells_x, g.cells_x));
                    }
                    if m.cells_y != g.cells_y {
                        return Err(mismatch(keys::GRID_CELLS_Y, m.cells_y, g.cells_y));
                    }
                    if m.channels != g.channels {
                        return Err(mismatch(keys::GRID_CHANNELS, m.channels, g.channels));
                    }
                }
                (m, g) => return Err(mismatch("phantom.grid", opt(&m), opt(&g))),
            }
            if let (Some(m), Some(g)) = (&c.grid_frame, &self.grid_frame) {
                if m.origin_x_m != g.origin_x_m {
                    return Err(mismatch(keys::GRID_ORIGIN_X_M, m.origin_x_m, g.origin_x_m));
                }
                if m.origin_y_m != g.origin_y_m {
                    return Err(mismatch(keys::GRID_ORIGIN_Y_M, m.origin_y_m, g.origin_y_m));
                }
                if m.height_bands_m != g.height_bands_m {
                    return Err(mismatch(
                        keys::GRID_HEIGHT_BANDS_M,
                        m.bands_text(),
                        g.bands_text(),
                    ));
                }
            }
        }
        if let Some(rate) = self.control_rate_hz {
            if !close(c.control_rate_hz, rate) {
                return Err(mismatch(keys::CONTROL_RATE_HZ, c.control_rate_hz, rate));
            }
        }
        if let (Some(m), Some(s)) = (c.action_scale, self.action_scale) {
            if !(close(m[0], s[0]) && close(m[1], s[1])) {
                return Err(mismatch(
                    keys::ACTION_SCALE,
                    format!("{},{}", m[0], m[1]),
                    format!("{},{}", s[0], s[1]),
                ));
            }
        }
        Ok(())
    }
}

/// Checks that an encoder and a decoder were made for each other (same latent space, rate).
pub fn check_pair(encoder: &ModelContract, decoder: &ModelContract) -> Result<(), ContractError> {
    let pair = |field: &'static str, e: String, d: String| {
        Err(ContractError::PairMismatch {
            field,
            encoder: e,
            decoder: d,
        })
    };
    if encoder.role != Role::Encoder {
        return Err(ContractError::WrongRole {
            expected: Role::Encoder,
            found: encoder.role,
        });
    }
    if decoder.role != Role::Decoder {
        return Err(ContractError::WrongRole {
            expected: Role::Decoder,
            found: decoder.role,
        });
    }
    if encoder.variant != decoder.variant {
        return pair(
            keys::VARIANT,
            encoder.variant.to_string(),
            decoder.variant.to_string(),
        );
    }
    if encoder.conditioned != decoder.conditioned {
        return pair(
            keys::CONDITIONED,
            encoder.conditioned.to_string(),
            decoder.conditioned.to_string(),
        );
    }
    if encoder.latent_dim != decoder.latent_dim {
        return pair(
            keys::LATENT_DIM,
            opt(&encoder.latent_dim),
            opt(&decoder.latent_dim),
        );
    }
    if encoder.codebook_size != decoder.codebook_size {
        return pair(
            keys::CODEBOOK_SIZE,
            opt(&encoder.codebook_size),
            opt(&decoder.codebook_size),
        );
    }
    if !close(encoder.control_rate_hz, decoder.control_rate_hz) {
        return pair(
            keys::CONTROL_RATE_HZ,
            encoder.control_rate_hz.to_string(),
            decoder.control_rate_hz.to_string(),
        );
    }
    Ok(())
}
