//! The metadata contract's key names and tensor names, in one place.
//!
//! Every Phantom model file (`encoder.onnx`, `decoder.onnx`, or a single-file policy) carries
//! these keys in the ONNX `ModelProto.metadata_props` (string → string). Training export writes
//! them through [`crate::ModelContract::to_metadata`]; the loader reads them through
//! [`crate::ModelContract::from_metadata`]. Which keys a file must carry depends on its role:
//!
//! | key | encoder | decoder | policy | value |
//! |---|---|---|---|---|
//! | [`CONTRACT_VERSION`] | ✓ | ✓ | ✓ | `1` |
//! | [`ROLE`] | ✓ | ✓ | ✓ | `encoder` \| `decoder` \| `policy` |
//! | [`VARIANT`] | ✓ | ✓ | ✓ | `lpc` \| `vq-lpc` \| `direct` (policy files only) |
//! | [`CONDITIONED`] | ✓ | ✓ | ✓ | `true` \| `false`: decoder takes the last action |
//! | [`TASK`] | ✓ | – | ✓ | `waypoint` \| `under_canopy` \| `row_change` |
//! | [`OBS_DIM`] | ✓ | – | ✓ | length of the flat observation vector |
//! | [`OBS_LAYOUT`] | ✓ | – | ✓ | free text, compared verbatim, e.g. `grid[3x64x64],last_action[2]` |
//! | [`OBS_UNITS`] | ✓ | – | ✓ | free text, compared verbatim, e.g. `grid:occupancy_0_1,last_action:m_s|rad_s` |
//! | [`LATENT_DIM`] | ✓ | ✓ | – | latent size M (LPC) or codeword size D (VQ-LPC) |
//! | [`CODEBOOK_SIZE`] | vq | vq | – | number of codewords K |
//! | [`ACTION_SCALE`] | – | ✓ | ✓ | `s_v,s_omega`: (v, ω) = raw action ⊙ scale, in m/s and rad/s |
//! | [`CONTROL_RATE_HZ`] | ✓ | ✓ | ✓ | rate the model was trained at |
//! | [`GRID_RESOLUTION_M`], [`GRID_CELLS_X`], [`GRID_CELLS_Y`], [`GRID_CHANNELS`] | grid obs | – | grid obs | occupancy-grid geometry; all four or none |
//! | [`GRID_ORIGIN_X_M`], [`GRID_ORIGIN_Y_M`], [`GRID_HEIGHT_BANDS_M`] | grid obs | – | grid obs | where the grid lies in the levelled base_link frame and the height band of each channel, `z0:z1,z0:z1,...` in metres; all three or none (files written before them have none, and the node's parameters then say) |
//!
//! The decoder carries no task: it is trained once in Stage I and frozen under every task's
//! encoder, so a task key on it would be a lie for two of the three tasks.

/// Version of this contract; bumped when a key changes meaning.
pub const CONTRACT_VERSION: &str = "phantom.contract_version";
/// The contract version this crate reads and writes.
pub const CONTRACT_VERSION_VALUE: u32 = 1;
/// Which part of the pipeline the file is: `encoder`, `decoder` or `policy` (single file).
pub const ROLE: &str = "phantom.role";
/// Latent action space: `lpc`, `vq-lpc`, or `direct` (no pre-trained decoder).
pub const VARIANT: &str = "phantom.variant";
/// `true` when the decoder is p(a | z, a_prev), i.e. takes the last action as a second input.
pub const CONDITIONED: &str = "phantom.conditioned";
/// Stage II task the encoder was trained for.
pub const TASK: &str = "phantom.task";
/// Length of the flat `obs` input.
pub const OBS_DIM: &str = "phantom.obs.dim";
/// Order and shape of the observation's parts, verbatim (the observation builder's name for it).
pub const OBS_LAYOUT: &str = "phantom.obs.layout";
/// Units / normalisation of the observation's parts, verbatim.
pub const OBS_UNITS: &str = "phantom.obs.units";
/// Size of the latent (LPC) or of one codeword (VQ-LPC).
pub const LATENT_DIM: &str = "phantom.latent.dim";
/// Number of codewords K (VQ-LPC only).
pub const CODEBOOK_SIZE: &str = "phantom.vq.codebook_size";
/// `s_v,s_omega`: the decoder's raw output is multiplied by this to give (v [m/s], ω [rad/s]).
pub const ACTION_SCALE: &str = "phantom.action.scale";
/// Control rate the model was trained at, in Hz; the node publishes cmd_vel at this rate.
pub const CONTROL_RATE_HZ: &str = "phantom.control_rate_hz";
/// Grid cell edge, metres.
pub const GRID_RESOLUTION_M: &str = "phantom.grid.resolution_m";
/// Grid cells along x (forward).
pub const GRID_CELLS_X: &str = "phantom.grid.cells_x";
/// Grid cells along y (left).
pub const GRID_CELLS_Y: &str = "phantom.grid.cells_y";
/// Grid channels (height bands).
pub const GRID_CHANNELS: &str = "phantom.grid.channels";
/// x of the grid's corner (outer edge of cell (0, 0)) in the levelled base_link frame, metres.
pub const GRID_ORIGIN_X_M: &str = "phantom.grid.origin_x_m";
/// y of the grid's corner, metres.
pub const GRID_ORIGIN_Y_M: &str = "phantom.grid.origin_y_m";
/// Height band `[z_min, z_max)` of each channel, in order: `z0:z1,z0:z1,...`, metres.
pub const GRID_HEIGHT_BANDS_M: &str = "phantom.grid.height_bands_m";

/// Tensor names: the I/O half of the contract. All float tensors are f32 with a leading batch
/// dimension of 1 (a symbolic batch dimension in the file is fixed to 1 at load time).
pub mod tensors {
    /// Encoder / policy input `[1, obs_dim]`: the observation, flattened (grid C×H×W row-major,
    /// then any vector parts) in the order of `phantom.obs.layout`.
    pub const OBS: &str = "obs";
    /// LPC encoder output `[1, M]`: the mean of the Gaussian head. Other outputs (log-std) are
    /// allowed and pruned at load time: deployment uses the mean.
    pub const LATENT_MEAN: &str = "latent_mean";
    /// VQ-LPC encoder output `[1, K]`: categorical logits over the codewords.
    pub const LOGITS: &str = "logits";
    /// LPC decoder input `[1, M]`.
    pub const LATENT: &str = "latent";
    /// VQ-LPC decoder input `[1]` int64: the chosen codeword's index. The codebook `[K, D]` is an
    /// initializer of the decoder file (it is frozen with the decoder in Stage II, so it ships
    /// with it), looked up with `Gather`.
    pub const CODE_INDEX: &str = "code_index";
    /// VQ-LPC decoder output `[1, D]`: the looked-up codeword, for diagnostics.
    pub const CODEWORD: &str = "codeword";
    /// Conditioned decoder input `[1, 2]`: the previous raw (unscaled) action.
    pub const LAST_ACTION: &str = "last_action";
    /// Decoder output `[1, 2]`: the raw action, before `phantom.action.scale`.
    pub const ACTION: &str = "action";
    /// Single-file (Isaac Lab style) policy output `[1, 2]`, raw.
    pub const ACTIONS: &str = "actions";
    /// Name of the codebook initializer in a VQ-LPC decoder.
    pub const CODEBOOK: &str = "codebook";
}
