//! The registry of twin effects: one file each, one line here each.
//!
//! `registry!` declares each effect's module and generates, from the one list:
//! [`Effect`] (the enum the twin dispatches over, no dynamic loading), [`EffectName`] (what
//! `effects:` in the params YAML lists, the module name), and the per-effect sub-maps of
//! [`TwinParams`](super::TwinParams).
use serde::{Deserialize, Serialize};

use super::effect::TwinEffect;
use super::state::{BodyVelocity, Rate, TwinInput, TwinState};
use super::uncertainty::Uncertainty;
use crate::settings_error::SettingsError;

macro_rules! registry {
    ($($module:ident => $Type:ident),* $(,)?) => {
        $(mod $module; pub use $module::$Type;)*

        /// The name of an effect, as listed in `effects:` (its module name, snake_case).
        #[derive(
            Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
        )]
        #[serde(rename_all = "snake_case")]
        pub enum EffectName {
            $(#[doc = concat!("[`", stringify!($Type), "`]")] $Type,)*
        }

        impl EffectName {
            /// The name as written in the params YAML.
            pub fn as_str(self) -> &'static str {
                match self {
                    $(EffectName::$Type => stringify!($module),)*
                }
            }
        }

        /// One configured effect (parameters and any internal state; serialised, the state
        /// an effect skips is lost, see [`TransportDelay`]).
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        pub enum Effect {
            $(#[doc = concat!("[`", stringify!($Type), "`]")] $Type($Type),)*
        }

        impl Effect {
            /// Which effect this is.
            pub fn name(&self) -> EffectName {
                match self {
                    $(Effect::$Type(_) => EffectName::$Type,)*
                }
            }
        }

        impl TwinEffect for Effect {
            #[inline]
            fn command(&mut self, target: TwinInput, state: &TwinState, dt_s: f64) -> TwinInput {
                match self { $(Effect::$Type(e) => e.command(target, state, dt_s),)* }
            }
            #[inline]
            fn rate(&self, rate: Rate, target: &TwinInput, state: &TwinState) -> Rate {
                match self { $(Effect::$Type(e) => e.rate(rate, target, state),)* }
            }
            #[inline]
            fn body(&self, body: BodyVelocity, state: &TwinState) -> BodyVelocity {
                match self { $(Effect::$Type(e) => e.body(body, state),)* }
            }
            #[inline]
            fn post(&self, state: &mut TwinState) {
                match self { $(Effect::$Type(e) => e.post(state),)* }
            }
            fn validate(&self, dt_s: f64) -> Result<(), SettingsError> {
                let (name, r) = match self {
                    $(Effect::$Type(e) => (stringify!($module), e.validate(dt_s)),)*
                };
                r.map_err(|e| SettingsError::new(format!("{name}.{}", e.field), e.reason))
            }
        }

        /// Twin parameters, the `twin: ros__parameters:` map of `params/twin.yaml`. Every field
        /// has a default (`#[serde(default)]`), so a partial file keeps the rest.
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(default, deny_unknown_fields)]
        pub struct TwinParams {
            /// Integration step, s. Default 0.02 (50 Hz, ten RK4 steps per NMPC interval of
            /// 0.2 s). [`Twin::step`](super::Twin::step) may be called with another step, but
            /// validation (lag stability) is against this one.
            pub dt_s: f64,
            /// Effects in use, in order (order matters within a stage; see the module docs).
            /// Default: `[velocity_limit, omega_gain, yaw_bias, first_order_lag,
            /// acceleration_limit]`.
            pub effects: Vec<EffectName>,
            /// Range of each identified parameter (`effect: {field: [lo, hi]}`), written by
            /// sysid, read by domain randomization. Default empty (not written).
            #[serde(skip_serializing_if = "Uncertainty::is_empty")]
            pub uncertainty: Uncertainty,
            $(
                #[doc = concat!("Parameters of `", stringify!($module), "` (used when listed in `effects`).")]
                pub $module: $Type,
            )*
        }

        impl Default for TwinParams {
            fn default() -> Self {
                Self {
                    dt_s: super::params::DEFAULT_DT_S,
                    effects: super::params::default_effects(),
                    uncertainty: Uncertainty::default(),
                    $($module: $Type::default(),)*
                }
            }
        }

        impl TwinParams {
            /// The configured effect called `name`.
            pub fn effect(&self, name: EffectName) -> Effect {
                match name {
                    $(EffectName::$Type => Effect::$Type(self.$module.clone()),)*
                }
            }
        }
    };
}

registry! {
    velocity_limit => VelocityLimit,
    omega_gain => OmegaGain,
    yaw_bias => YawBias,
    first_order_lag => FirstOrderLag,
    acceleration_limit => AccelerationLimit,
    wheel_slip => WheelSlip,
    external_force => ExternalForce,
    transport_delay => TransportDelay,
    deadband => Deadband,
    lr_asymmetry => LrAsymmetry,
    speed_slip => SpeedSlip,
    lateral_slip => LateralSlip,
    residual_terms => ResidualTerms,
}

pub use residual_terms::{Channel as TermChannel, Feature as TermFeature, Term, MAX_TERMS};
