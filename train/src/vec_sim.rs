//! Many twins at once: struct-of-arrays state, one call steps them all, over scoped threads.
//!
//! Each environment owns its RNG stream (seeded from the simulator seed and its index), its
//! effect chain (with its domain-randomized slip and force) and, when enabled, its LiDAR
//! emulator (with its drawn noise) and grid builder. Environments never share mutable state and
//! each is stepped by the same code whichever thread runs it, so results are bit-identical for
//! any thread count. The twin step is [`phantom_core::twin::step_state`], the scan
//! [`LidarEmulator::scan`], the grid [`GridBuilder::build_from_points`]: the same code the
//! single twin, the nodes and real clouds use.
use phantom_core::grid::{BandGrid, GridBuilder, GridSettings, Levelling};
use phantom_core::twin::{step_state, Effect, TwinInput, TwinParams, TwinState};
use phantom_core::world::{Field, FieldSettings, Footprint, LidarEmulator, LidarSettings, Pose2};
use phantom_core::SettingsError;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::domain_randomization::DomainRandomization;
use crate::error::SimError;

/// Simulator settings (start-up only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VecSimSettings {
    /// Number of environments, 1..=65536. Default 1024.
    pub envs: usize,
    /// Worker threads, 1..=64 (the caller's thread is one of them). Default 2.
    pub threads: usize,
    /// Seed of everything random. Default 0.
    pub seed: u64,
    /// Distinct randomized fields shared among the environments, ≥ 1. Default 8 (a field is
    /// ~40 kB; one per environment would not fit in cache).
    pub field_pool: usize,
    /// Emulate the LiDAR every step. Default false.
    pub lidar: bool,
    /// Build the occupancy grid from the scan every step (needs `lidar`). Default true.
    pub grid: bool,
}

impl Default for VecSimSettings {
    fn default() -> Self {
        Self {
            envs: 1024,
            threads: 2,
            seed: 0,
            field_pool: 8,
            lidar: false,
            grid: true,
        }
    }
}

impl VecSimSettings {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), SettingsError> {
        let bad = |f: &str, what: &str, v: usize| {
            Err(SettingsError::new(
                f,
                format!("must be in {what}, found {v}"),
            ))
        };
        if !(1..=65536).contains(&self.envs) {
            return bad("envs", "1..=65536", self.envs);
        }
        if !(1..=64).contains(&self.threads) {
            return bad("threads", "1..=64", self.threads);
        }
        if !(1..=4096).contains(&self.field_pool) {
            return bad("field_pool", "1..=4096", self.field_pool);
        }
        Ok(())
    }
}

/// Per-environment parts that are not the hot state.
#[derive(Debug, Clone)]
struct EnvAux {
    effects: Vec<Effect>,
    rng: Pcg64Mcg,
    field: usize,
    impulse_p: f64,
    lidar: Option<LidarEmulator>,
    grid: Option<GridBuilder>,
    ranges: Vec<f32>,
    points: Vec<[f32; 3]>,
}

/// The environments' hot state, one array per component.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
struct Soa {
    x_m: Vec<f64>,
    y_m: Vec<f64>,
    theta_rad: Vec<f64>,
    v_m_s: Vec<f64>,
    omega_rad_s: Vec<f64>,
    collided: Vec<bool>,
}

/// What changes in a [`VecSim`] as it runs, for a checkpoint: the environments' states, their
/// effects (with the drawn randomisation and any internal state), streams and fields, and the
/// step count. Not the field pool: a simulator built with the same settings regenerates it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct VecSimState {
    soa: Soa,
    envs: Vec<EnvState>,
    steps: u64,
}

/// One environment's part of a [`VecSimState`].
#[derive(Debug, Clone, Serialize, Deserialize)]
struct EnvState {
    effects: Vec<Effect>,
    rng: Pcg64Mcg,
    field: usize,
    impulse_p: f64,
}

/// One thread's share.
struct Chunk<'a> {
    x_m: &'a mut [f64],
    y_m: &'a mut [f64],
    theta_rad: &'a mut [f64],
    v_m_s: &'a mut [f64],
    omega_rad_s: &'a mut [f64],
    collided: &'a mut [bool],
    aux: &'a mut [EnvAux],
    cmds: &'a [TwinInput],
}

/// What every environment's step reads.
struct Ctx<'a> {
    dt_s: f64,
    stamp_ns: u64,
    fields: &'a [Field],
    footprint: Footprint,
    impulse_yaw_rate_rad_s: [f64; 2],
}

/// N twins in N randomized fields.
#[derive(Debug, Clone)]
pub struct VecSim {
    settings: VecSimSettings,
    dt_s: f64,
    dr: DomainRandomization,
    base_effects: Vec<Effect>,
    base_lidar: LidarSettings,
    grid_settings: GridSettings,
    footprint: Footprint,
    fields: Vec<Field>,
    soa: Soa,
    aux: Vec<EnvAux>,
    steps: u64,
}

/// The seed of environment `i`'s stream: a SplitMix64 scramble, so neighbouring indices get
/// unrelated streams.
fn env_seed(seed: u64, i: u64) -> u64 {
    let mut z = seed ^ i.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl VecSim {
    /// Builds the field pool and every environment, each reset with its own draw.
    pub fn new(
        settings: VecSimSettings,
        twin: &TwinParams,
        dr: &DomainRandomization,
        field: &FieldSettings,
        lidar: &LidarSettings,
        grid: &GridSettings,
    ) -> Result<Self, SimError> {
        settings.validate()?;
        dr.validate()?;
        lidar.validate()?;
        grid.validate()?;
        let base_effects = twin.build_effects()?;
        let mut field_rng = Pcg64Mcg::seed_from_u64(env_seed(settings.seed, u64::MAX));
        let fields = (0..settings.field_pool)
            .map(|_| Field::generate(&dr.field(field, &mut field_rng), &mut field_rng))
            .collect::<Result<Vec<_>, _>>()?;
        let n = settings.envs;
        let aux = (0..n)
            .map(|i| EnvAux {
                effects: Vec::new(),
                rng: Pcg64Mcg::seed_from_u64(env_seed(settings.seed, i as u64)),
                field: 0,
                impulse_p: 0.0,
                lidar: None,
                grid: None,
                ranges: Vec::new(),
                points: Vec::new(),
            })
            .collect();
        let mut sim = Self {
            dt_s: twin.dt_s,
            dr: dr.clone(),
            base_effects,
            base_lidar: lidar.clone(),
            grid_settings: grid.clone(),
            footprint: Footprint::default(),
            fields,
            soa: Soa {
                x_m: vec![0.0; n],
                y_m: vec![0.0; n],
                theta_rad: vec![0.0; n],
                v_m_s: vec![0.0; n],
                omega_rad_s: vec![0.0; n],
                collided: vec![false; n],
            },
            aux,
            steps: 0,
            settings,
        };
        for i in 0..n {
            sim.reset(i)?;
        }
        Ok(sim)
    }

    /// Number of environments.
    pub fn envs(&self) -> usize {
        self.settings.envs
    }

    /// Steps taken since construction.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Starts a new episode in environment `i` (out-of-range `i` is ignored): draws the
    /// randomization from its stream, picks a field and a corridor, spawns before the rows.
    pub fn reset(&mut self, i: usize) -> Result<(), SimError> {
        let Some(aux) = self.aux.get_mut(i) else {
            return Ok(());
        };
        let draw = self.dr.draw(&mut aux.rng);
        aux.field = aux.rng.random_range(0..self.fields.len());
        let field = &self.fields[aux.field];
        let corridor = aux.rng.random_range(0..field.corridors());
        let [back, lateral, heading] = draw.spawn;
        let entry = field.corridor_entry(corridor, back);
        let (sin, cos) = entry.theta_rad.sin_cos();
        self.soa.x_m[i] = entry.x_m - sin * lateral;
        self.soa.y_m[i] = entry.y_m + cos * lateral;
        self.soa.theta_rad[i] = entry.theta_rad + heading;
        self.soa.v_m_s[i] = 0.0;
        self.soa.omega_rad_s[i] = 0.0;
        self.soa.collided[i] = false;
        aux.effects = self.dr.effects(&self.base_effects, &draw);
        aux.impulse_p = (draw.impulse_rate_hz * self.dt_s).min(1.0);
        if self.settings.lidar {
            aux.lidar = Some(LidarEmulator::new(self.dr.lidar(&self.base_lidar, &draw))?);
            if self.settings.grid && aux.grid.is_none() {
                aux.grid = Some(GridBuilder::new(self.grid_settings.clone())?);
            }
        }
        Ok(())
    }

    /// The running state, for a checkpoint. Refused with LiDAR (its emulators and grids are
    /// not held) and for an effect whose internal state serialisation skips (a transport
    /// delay's command line): restored, such a simulator would not continue as this one.
    pub(crate) fn snapshot(&self) -> Result<VecSimState, SimError> {
        if self.settings.lidar {
            return Err(SimError::Snapshot(
                "the LiDAR emulators and grids are not held".into(),
            ));
        }
        let envs: Vec<EnvState> = self
            .aux
            .iter()
            .map(|a| EnvState {
                effects: a.effects.clone(),
                rng: a.rng.clone(),
                field: a.field,
                impulse_p: a.impulse_p,
            })
            .collect();
        for (i, e) in envs.iter().enumerate() {
            let back = serde_json::to_value(&e.effects)
                .and_then(serde_json::from_value::<Vec<Effect>>)
                .map_err(|err| SimError::Snapshot(format!("environment {i}: {err}")))?;
            if let Some(k) = (0..back.len()).find(|&k| back[k] != e.effects[k]) {
                return Err(SimError::Snapshot(format!(
                    "environment {i}: effect {} has state a snapshot does not hold",
                    e.effects[k].name().as_str()
                )));
            }
        }
        Ok(VecSimState {
            soa: self.soa.clone(),
            envs,
            steps: self.steps,
        })
    }

    /// Continues from `state`, a [`snapshot`](Self::snapshot) of a simulator built with the
    /// same settings (refused when its sizes say otherwise).
    pub(crate) fn restore(&mut self, state: VecSimState) -> Result<(), SimError> {
        let n = self.settings.envs;
        let s = &state.soa;
        let lengths = [
            state.envs.len(),
            s.x_m.len(),
            s.y_m.len(),
            s.theta_rad.len(),
            s.v_m_s.len(),
            s.omega_rad_s.len(),
            s.collided.len(),
        ];
        if lengths.iter().any(|&l| l != n) {
            return Err(SimError::Snapshot(format!(
                "taken of {lengths:?} environments, this simulator has {n}"
            )));
        }
        if let Some(e) = state.envs.iter().find(|e| e.field >= self.fields.len()) {
            return Err(SimError::Snapshot(format!(
                "field {} of a pool of {}",
                e.field,
                self.fields.len()
            )));
        }
        for (aux, e) in self.aux.iter_mut().zip(state.envs) {
            aux.effects = e.effects;
            aux.rng = e.rng;
            aux.field = e.field;
            aux.impulse_p = e.impulse_p;
        }
        self.soa = state.soa;
        self.steps = state.steps;
        Ok(())
    }

    /// The state of environment `i`.
    pub fn state(&self, i: usize) -> Option<TwinState> {
        Some(TwinState {
            x_m: *self.soa.x_m.get(i)?,
            y_m: self.soa.y_m[i],
            theta_rad: self.soa.theta_rad[i],
            v_m_s: self.soa.v_m_s[i],
            omega_rad_s: self.soa.omega_rad_s[i],
        })
    }

    /// Whether environment `i`'s footprint touched a stem or obstacle in the last step.
    pub fn collided(&self, i: usize) -> Option<bool> {
        self.soa.collided.get(i).copied()
    }

    /// The field environment `i` drives in.
    pub fn field(&self, i: usize) -> Option<&Field> {
        self.fields.get(self.aux.get(i)?.field)
    }

    /// Environment `i`'s last scan, lidar-frame points (empty without LiDAR).
    pub fn points(&self, i: usize) -> Option<&[[f32; 3]]> {
        Some(&self.aux.get(i)?.points)
    }

    /// Environment `i`'s last occupancy grid (with LiDAR and grid enabled).
    pub fn grid(&self, i: usize) -> Option<&BandGrid> {
        Some(self.aux.get(i)?.grid.as_ref()?.grid())
    }

    /// Advances every environment by one step of the twin's `dt_s` with its command.
    pub fn step(&mut self, cmds: &[TwinInput]) -> Result<(), SimError> {
        self.run(cmds, false)
    }

    /// The benchmark's floor: one explicit-Euler unicycle step (`x += v cos θ dt`, …, v and ω
    /// set to the command) over the same arrays and threads, with nothing else.
    pub fn step_unicycle_floor(&mut self, cmds: &[TwinInput]) -> Result<(), SimError> {
        self.run(cmds, true)
    }

    fn run(&mut self, cmds: &[TwinInput], floor: bool) -> Result<(), SimError> {
        let n = self.settings.envs;
        if cmds.len() != n {
            return Err(SimError::CommandCount {
                envs: n,
                found: cmds.len(),
            });
        }
        self.steps += 1;
        let ctx = Ctx {
            dt_s: self.dt_s,
            stamp_ns: (self.steps as f64 * self.dt_s * 1e9).round() as u64,
            fields: &self.fields,
            footprint: self.footprint,
            impulse_yaw_rate_rad_s: self.dr.impulse_yaw_rate_rad_s,
        };
        let per = n.div_ceil(self.settings.threads).max(1);
        let mut chunks = split(&mut self.soa, &mut self.aux, cmds, per);
        let work = |c: &mut Chunk<'_>| {
            if floor {
                step_floor(c, ctx.dt_s)
            } else {
                step_chunk(c, &ctx)
            }
        };
        let Some((first, rest)) = chunks.split_first_mut() else {
            return Ok(());
        };
        if rest.is_empty() {
            work(first);
            return Ok(());
        }
        std::thread::scope(|s| {
            let mut handles = Vec::with_capacity(rest.len());
            for (k, c) in rest.iter_mut().enumerate() {
                let h = std::thread::Builder::new()
                    .name(format!("vecsim-{}", k + 1))
                    .spawn_scoped(s, || work(c))
                    .map_err(|e| SimError::Thread(e.to_string()))?;
                handles.push(h);
            }
            work(first);
            for h in handles {
                h.join()
                    .map_err(|_| SimError::Thread("a worker panicked".into()))?;
            }
            Ok(())
        })
    }
}

fn split<'a>(
    soa: &'a mut Soa,
    aux: &'a mut [EnvAux],
    cmds: &'a [TwinInput],
    per: usize,
) -> Vec<Chunk<'a>> {
    let mut out = Vec::new();
    let mut c = Chunk {
        x_m: &mut soa.x_m,
        y_m: &mut soa.y_m,
        theta_rad: &mut soa.theta_rad,
        v_m_s: &mut soa.v_m_s,
        omega_rad_s: &mut soa.omega_rad_s,
        collided: &mut soa.collided,
        aux,
        cmds,
    };
    while !c.x_m.is_empty() {
        let k = per.min(c.x_m.len());
        let (x0, x1) = std::mem::take(&mut c.x_m).split_at_mut(k);
        let (y0, y1) = std::mem::take(&mut c.y_m).split_at_mut(k);
        let (t0, t1) = std::mem::take(&mut c.theta_rad).split_at_mut(k);
        let (v0, v1) = std::mem::take(&mut c.v_m_s).split_at_mut(k);
        let (w0, w1) = std::mem::take(&mut c.omega_rad_s).split_at_mut(k);
        let (c0, c1) = std::mem::take(&mut c.collided).split_at_mut(k);
        let (a0, a1) = std::mem::take(&mut c.aux).split_at_mut(k);
        let (m0, m1) = c.cmds.split_at(k);
        out.push(Chunk {
            x_m: x0,
            y_m: y0,
            theta_rad: t0,
            v_m_s: v0,
            omega_rad_s: w0,
            collided: c0,
            aux: a0,
            cmds: m0,
        });
        c = Chunk {
            x_m: x1,
            y_m: y1,
            theta_rad: t1,
            v_m_s: v1,
            omega_rad_s: w1,
            collided: c1,
            aux: a1,
            cmds: m1,
        };
    }
    out
}

fn step_chunk(c: &mut Chunk<'_>, ctx: &Ctx<'_>) {
    for j in 0..c.x_m.len() {
        let aux = &mut c.aux[j];
        let s0 = TwinState {
            x_m: c.x_m[j],
            y_m: c.y_m[j],
            theta_rad: c.theta_rad[j],
            v_m_s: c.v_m_s[j],
            omega_rad_s: c.omega_rad_s[j],
        };
        let mut s = step_state(s0, c.cmds[j], &mut aux.effects, ctx.dt_s);
        // A sudden impulse torque: a yaw-rate kick the actuators then have to recover from.
        if aux.impulse_p > 0.0 && aux.rng.random::<f64>() < aux.impulse_p {
            let [lo, hi] = ctx.impulse_yaw_rate_rad_s;
            let kick = lo + (hi - lo) * aux.rng.random::<f64>();
            s.omega_rad_s += if aux.rng.random::<bool>() {
                kick
            } else {
                -kick
            };
        }
        let field = &ctx.fields[aux.field];
        let pose = Pose2 {
            x_m: s.x_m,
            y_m: s.y_m,
            theta_rad: s.theta_rad,
        };
        c.collided[j] = ctx.footprint.collides(field.index(), &pose);
        if let Some(lidar) = &aux.lidar {
            lidar.scan(
                field.index(),
                &pose,
                &mut aux.rng,
                &mut aux.ranges,
                &mut aux.points,
            );
            if let Some(grid) = &mut aux.grid {
                grid.build_from_points(aux.points.iter().copied(), &Levelling::NONE, ctx.stamp_ns);
            }
        }
        c.x_m[j] = s.x_m;
        c.y_m[j] = s.y_m;
        c.theta_rad[j] = s.theta_rad;
        c.v_m_s[j] = s.v_m_s;
        c.omega_rad_s[j] = s.omega_rad_s;
    }
}

fn step_floor(c: &mut Chunk<'_>, dt_s: f64) {
    for j in 0..c.x_m.len() {
        let (v, w) = (c.cmds[j].v_m_s, c.cmds[j].omega_rad_s);
        let (sin, cos) = c.theta_rad[j].sin_cos();
        c.x_m[j] += v * cos * dt_s;
        c.y_m[j] += v * sin * dt_s;
        c.theta_rad[j] += w * dt_s;
        c.v_m_s[j] = v;
        c.omega_rad_s[j] = w;
    }
}

#[cfg(test)]
mod tests;
