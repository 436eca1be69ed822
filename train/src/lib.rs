//! Phantom's learning pipeline. So far: the vectorized twin simulator with the thesis' domain
//! randomization ([`VecSim`], [`DomainRandomization`]); Stage I imitation and Stage II PPO
//! build on it (see the open training issue).
mod domain_randomization;
mod error;
mod vec_sim;

pub use domain_randomization::{DomainRandomization, EnvDraw};
pub use error::SimError;
pub use vec_sim::{VecSim, VecSimSettings};
