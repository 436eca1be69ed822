//! The left–right mirror of an observation and a command: what a policy trained on left row
//! changes sees when the robot makes a right one.
//!
//! Mirroring the world across the robot's x axis (y → −y) turns a right maneuver into the left
//! one. For the observation that is: the occupancy grid flipped across x (cell row `iy` ↔
//! `cells_y − 1 − iy` in every band; the grid must be centred on the x axis, which the caller
//! checks, e.g. the field pipeline), the waypoint's y negated, and the last command's ω
//! negated (a left turn is a right one seen in a mirror); the policy's (v, ω) comes back with
//! ω negated. v and x are untouched. [`crate::CommandPath`] applies it when mirrored, so the
//! nodes, replay and the twin harnesses, and training or evaluation if they turn it on, run the
//! same mirror.
use crate::contract::GridGeometry;
use crate::observation::ObservationBuilder;

/// Writes the mirror image of `obs` (a `[bands, cells_y, cells_x]` grid of `grid`, then the
/// waypoint and last action where present) into `out`, resized to its length.
pub fn mirror_observation(obs: &ObservationBuilder, grid: &GridGeometry, out: &mut Vec<f32>) {
    let values = obs.values();
    out.clear();
    out.extend_from_slice(values);
    let cells = obs.grid_range();
    let (nx, ny) = (grid.cells_x as usize, grid.cells_y as usize);
    if !cells.is_empty() && nx * ny > 0 {
        let src = &values[cells.clone()];
        let dst = &mut out[cells];
        for (band_src, band_dst) in src.chunks_exact(nx * ny).zip(dst.chunks_exact_mut(nx * ny)) {
            for iy in 0..ny {
                let from = &band_src[iy * nx..(iy + 1) * nx];
                band_dst[(ny - 1 - iy) * nx..(ny - iy) * nx].copy_from_slice(from);
            }
        }
    }
    if let Some(at) = obs.waypoint_index() {
        out[at + 1] = -out[at + 1];
    }
    if let Some(at) = obs.last_action_index() {
        out[at + 1] = -out[at + 1];
    }
}

/// A (v, ω) seen in the mirror: ω negated.
pub fn mirror_action(a: [f32; 2]) -> [f32; 2] {
    [a[0], -a[1]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::Task;

    const GRID: GridGeometry = GridGeometry {
        resolution_m: 0.5,
        cells_x: 3,
        cells_y: 4,
        channels: 2,
    };

    #[test]
    fn the_grid_flips_across_x_and_the_waypoint_and_turn_change_side() {
        let mut b = ObservationBuilder::new(Task::ROW_CHANGE, &GRID, true);
        // One occupied cell per band: band 0 at (ix 1, iy 0) (right edge), band 1 at (2, 3).
        b.grid_mut()[1] = 1.0;
        b.grid_mut()[12 + 3 * 3 + 2] = 0.5;
        b.set_waypoint([1.5, -0.4]);
        b.set_last_action([0.3, -0.9]);
        let mut m = Vec::new();
        mirror_observation(&b, &GRID, &mut m);
        let mut want = vec![0.0; 24 + 4];
        want[3 * 3 + 1] = 1.0; // band 0, iy 3 (left edge)
        want[12 + 2] = 0.5; // band 1, iy 0
        want[24..].copy_from_slice(&[1.5, 0.4, 0.3, 0.9]);
        assert_eq!(m, want);
        // Mirroring twice is the identity.
        let mut twice = ObservationBuilder::new(Task::ROW_CHANGE, &GRID, true);
        twice.grid_mut().copy_from_slice(&m[..24]);
        twice.set_waypoint([m[24], m[25]]);
        twice.set_last_action([m[26], m[27]]);
        let mut back = Vec::new();
        mirror_observation(&twice, &GRID, &mut back);
        assert_eq!(back, b.values());
        assert_eq!(mirror_action([0.4, 1.1]), [0.4, -1.1]);
    }
}
