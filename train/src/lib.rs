//! Phantom's learning pipeline (Stage I imitation into a latent space, Stage II PPO on the frozen
//! decoder). Not built yet: see the open training issue.
