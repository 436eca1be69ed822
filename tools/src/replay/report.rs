//! The replay report: what the pipeline would have done, against what was recorded.
//!
//! `report.json` holds only what follows from the bag (deterministic: replaying twice gives
//! the same file); the per-cycle compute times, which depend on the machine and the moment, are
//! in [`Timing`] (`timing.json`) beside it.
//!
//! Agreement pairs every recorded command (log time t) with the replayed command in force at t,
//! the last replayed tick at or before t (zero-order hold, what the robot would have been
//! executing). For a bag recorded from a live run that is the tick the live command came from,
//! as long as the recorder received it within one period.
use serde::Serialize;

use super::engine::ReplayOutcome;
use super::off_recording::{off_recording_rate, OffRecordingRate};
use super::schedule::ScheduleSource;

/// Report settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportSettings {
    /// Length of an agreement segment, s. Default 10.
    pub segment_s: f64,
    /// Histogram bins per axis. Default 24.
    pub bins: usize,
    /// An input gap is an interval longer than this many median periods. Default 2.5.
    pub gap_factor: f64,
    /// (v, ω) limits: histogram range and off-recording scale. Default the safety filter's (1.2, 6.0).
    pub limits: [f64; 2],
}

impl Default for ReportSettings {
    fn default() -> Self {
        Self {
            segment_s: 10.0,
            bins: 24,
            gap_factor: 2.5,
            limits: [1.2, 6.0],
        }
    }
}

/// Error statistics of a set of (replayed, recorded) pairs.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Agreement {
    /// Pairs compared.
    pub pairs: usize,
    /// RMSE of v, m/s.
    pub rmse_v_m_s: f64,
    /// RMSE of ω, rad/s.
    pub rmse_omega_rad_s: f64,
    /// Largest |Δv|, m/s.
    pub max_abs_v_m_s: f64,
    /// Largest |Δω|, rad/s.
    pub max_abs_omega_rad_s: f64,
    /// Pearson correlation of v (null when either side is constant).
    pub corr_v: Option<f64>,
    /// Pearson correlation of ω.
    pub corr_omega: Option<f64>,
    /// Pairs bit-identical in both v and ω.
    pub identical: usize,
}

/// Agreement over one time segment.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Segment {
    /// Start, s from the bag start.
    pub start_s: f64,
    /// End, s.
    pub end_s: f64,
    /// Its statistics.
    #[serde(flatten)]
    pub agreement: Agreement,
}

/// A histogram pair.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Histogram {
    /// Bin edges (bins + 1).
    pub edges: Vec<f64>,
    /// Replayed counts.
    pub replayed: Vec<u64>,
    /// Recorded counts.
    pub recorded: Vec<u64>,
}

/// One input topic's timing.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct InputStats {
    /// Topic.
    pub topic: String,
    /// Messages.
    pub messages: usize,
    /// Median interval, s.
    pub median_period_s: Option<f64>,
    /// Intervals longer than `gap_factor` medians.
    pub gaps: usize,
    /// Longest interval, s.
    pub largest_gap_s: Option<f64>,
    /// The first gaps: (start s from bag start, length s).
    pub gap_events: Vec<(f64, f64)>,
}

/// A run of ticks the safety filter zeroed for the same reason.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct StaleEvent {
    /// First tick, s from the bag start.
    pub start_s: f64,
    /// Last tick, s.
    pub end_s: f64,
    /// Ticks in the run.
    pub ticks: usize,
    /// The safety status.
    pub reason: String,
}

/// Whether the replay ticked on the live node's own ticks with the live grids.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct LiveCheck {
    /// Recorded statuses.
    pub statuses: usize,
    /// Ticks whose cloud stamp differs from the live one (input order differed).
    pub grid_stamp_mismatches: usize,
    /// Ticks whose command differs bitwise from the live status's command.
    pub cmd_mismatches: usize,
    /// Of those, the ones after the first tick whose command agreed: a recording that starts
    /// while the node is already moving leaves the replay's rate limiter without the live
    /// history for its first ticks; after one agreement the histories are the same, and any
    /// further difference is the replay deciding otherwise than the node did.
    pub cmd_mismatches_after_sync: usize,
}

/// `report.json`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Report {
    /// The input bag.
    pub bag: String,
    /// Node replayed.
    pub node: String,
    /// Tick source.
    pub schedule: ScheduleSource,
    /// Bag seconds replayed.
    pub bag_s: f64,
    /// Messages read.
    pub messages_in: u64,
    /// Messages written.
    pub messages_out: u64,
    /// Ticks run.
    pub ticks: usize,
    /// Damage met in the input (empty for a sound bag).
    pub damage: Vec<String>,
    /// What the read passed over without checking (no data lost there).
    pub unchecked: Vec<String>,
    /// Agreement with the recorded commands, over the whole bag.
    pub agreement: Option<Agreement>,
    /// Per segment.
    pub segments: Vec<Segment>,
    /// Check against the live node's statuses, when recorded.
    pub live_check: Option<LiveCheck>,
    /// v histogram, m/s.
    pub hist_v: Histogram,
    /// ω histogram, rad/s.
    pub hist_omega: Histogram,
    /// Share of replayed commands off the recorded ones (see `off_recording.rs`).
    pub off_recording: Option<OffRecordingRate>,
    /// Input timing.
    pub inputs: Vec<InputStats>,
    /// Ticks zeroed by the safety filter.
    pub zeroed_ticks: usize,
    /// Runs of zeroed ticks (stale inputs, non-finite outputs).
    pub stale_events: Vec<StaleEvent>,
    /// Inputs rejected by the pipeline.
    pub input_errors: usize,
    /// The first few, as text.
    pub first_input_errors: Vec<String>,
    /// Policy failures.
    pub tick_errors: usize,
}

/// `timing.json`: wall-clock numbers, machine-dependent.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Timing {
    /// Ticks timed.
    pub ticks: usize,
    /// Mean compute per tick, ms.
    pub mean_ms: f64,
    /// Median, ms.
    pub p50_ms: f64,
    /// 99th percentile, ms.
    pub p99_ms: f64,
    /// Largest, ms.
    pub max_ms: f64,
    /// Wall time of the replay, s.
    pub wall_s: f64,
    /// Bag seconds replayed.
    pub bag_s: f64,
    /// Bag seconds per wall second.
    pub realtime_factor: f64,
}

fn agreement(pairs: &[([f64; 2], [f64; 2])]) -> Option<Agreement> {
    if pairs.is_empty() {
        return None;
    }
    let n = pairs.len() as f64;
    let rmse = |k: usize| {
        (pairs
            .iter()
            .map(|(a, b)| (a[k] - b[k]).powi(2))
            .sum::<f64>()
            / n)
            .sqrt()
    };
    let max_abs = |k: usize| {
        pairs
            .iter()
            .map(|(a, b)| (a[k] - b[k]).abs())
            .fold(0.0, f64::max)
    };
    let corr = |k: usize| {
        let ma = pairs.iter().map(|p| p.0[k]).sum::<f64>() / n;
        let mb = pairs.iter().map(|p| p.1[k]).sum::<f64>() / n;
        let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
        for (a, b) in pairs {
            sab += (a[k] - ma) * (b[k] - mb);
            saa += (a[k] - ma).powi(2);
            sbb += (b[k] - mb).powi(2);
        }
        let d = (saa * sbb).sqrt();
        (d > 0.0 && d.is_finite()).then(|| sab / d)
    };
    Some(Agreement {
        pairs: pairs.len(),
        rmse_v_m_s: rmse(0),
        rmse_omega_rad_s: rmse(1),
        max_abs_v_m_s: max_abs(0),
        max_abs_omega_rad_s: max_abs(1),
        corr_v: corr(0),
        corr_omega: corr(1),
        identical: pairs
            .iter()
            .filter(|(a, b)| a[0].to_bits() == b[0].to_bits() && a[1].to_bits() == b[1].to_bits())
            .count(),
    })
}

fn histogram(replayed: &[f64], recorded: &[f64], limit: f64, bins: usize) -> Histogram {
    let bins = bins.max(1);
    let edges = (0..=bins)
        .map(|i| -limit + 2.0 * limit * i as f64 / bins as f64)
        .collect();
    let count = |xs: &[f64]| {
        let mut c = vec![0u64; bins];
        for &x in xs.iter().filter(|x| x.is_finite()) {
            let i = ((x + limit) / (2.0 * limit) * bins as f64).floor();
            // Values at or past the limits go to the end bins.
            c[(i.max(0.0) as usize).min(bins - 1)] += 1;
        }
        c
    };
    Histogram {
        edges,
        replayed: count(replayed),
        recorded: count(recorded),
    }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let k = ((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[k]
}

/// The (replayed, recorded, recorded log time) pairs of the zero-order-hold rule.
pub fn pairs(o: &ReplayOutcome) -> Vec<([f64; 2], [f64; 2], u64)> {
    let mut out = Vec::new();
    let mut i = 0usize;
    for &(t, rec) in &o.recorded_cmds {
        while i < o.ticks.len() && o.ticks[i].t_ns <= t {
            i += 1;
        }
        if i > 0 {
            out.push((o.ticks[i - 1].cmd, rec, t));
        }
    }
    out
}

impl Report {
    /// Builds the report of a replay.
    pub fn build(o: &ReplayOutcome, bag: &str, node: &str, s: &ReportSettings) -> Self {
        let t0 = o.span_ns.map_or(0, |x| x.0);
        let rel = |t: u64| t.saturating_sub(t0) as f64 * 1e-9;
        let all = pairs(o);
        let flat: Vec<_> = all.iter().map(|p| (p.0, p.1)).collect();
        let mut segments = Vec::new();
        if s.segment_s > 0.0 {
            let mut start = 0usize;
            while start < all.len() {
                let seg = (rel(all[start].2) / s.segment_s).floor();
                let end = all[start..]
                    .iter()
                    .position(|p| (rel(p.2) / s.segment_s).floor() != seg)
                    .map_or(all.len(), |k| start + k);
                if let Some(agreement) = agreement(&flat[start..end]) {
                    segments.push(Segment {
                        start_s: seg * s.segment_s,
                        end_s: (seg + 1.0) * s.segment_s,
                        agreement,
                    });
                }
                start = end;
            }
        }
        let live_check = (!o.recorded_status.is_empty()).then(|| {
            let by_t: std::collections::HashMap<u64, &super::engine::TickRecord> =
                o.ticks.iter().map(|t| (t.t_ns, t)).collect();
            let mut grid = 0;
            let mut cmd = 0;
            let mut after_sync = 0;
            let mut synced = false;
            for st in &o.recorded_status {
                let Some(t) = by_t.get(&st.t_ns) else {
                    continue;
                };
                grid += usize::from(t.grid_stamp_ns != st.grid_stamp_ns);
                let same = st.cmd.is_some_and(|c| {
                    c[0].to_bits() == t.cmd[0].to_bits() && c[1].to_bits() == t.cmd[1].to_bits()
                });
                cmd += usize::from(!same);
                after_sync += usize::from(synced && !same);
                synced |= same;
            }
            LiveCheck {
                statuses: o.recorded_status.len(),
                grid_stamp_mismatches: grid,
                cmd_mismatches: cmd,
                cmd_mismatches_after_sync: after_sync,
            }
        });
        let rep_v: Vec<f64> = o.ticks.iter().map(|t| t.cmd[0]).collect();
        let rep_w: Vec<f64> = o.ticks.iter().map(|t| t.cmd[1]).collect();
        let rec_v: Vec<f64> = o.recorded_cmds.iter().map(|c| c.1[0]).collect();
        let rec_w: Vec<f64> = o.recorded_cmds.iter().map(|c| c.1[1]).collect();
        let rec: Vec<[f64; 2]> = o.recorded_cmds.iter().map(|c| c.1).collect();
        let rep: Vec<[f64; 2]> = o.ticks.iter().map(|t| t.cmd).collect();

        let inputs = o
            .input_times
            .iter()
            .map(|(topic, times)| {
                let dts: Vec<f64> = times
                    .windows(2)
                    .map(|w| w[1].saturating_sub(w[0]) as f64 * 1e-9)
                    .collect();
                let mut sorted = dts.clone();
                sorted.sort_by(f64::total_cmp);
                let median = (!sorted.is_empty()).then(|| percentile(&sorted, 0.5));
                let limit = median.map_or(f64::INFINITY, |m| m * s.gap_factor);
                let gap_events: Vec<(f64, f64)> = times
                    .windows(2)
                    .zip(&dts)
                    .filter(|(_, &dt)| dt > limit)
                    .map(|(w, &dt)| (rel(w[0]), dt))
                    .collect();
                InputStats {
                    topic: topic.clone(),
                    messages: times.len(),
                    median_period_s: median,
                    gaps: gap_events.len(),
                    largest_gap_s: sorted.last().copied(),
                    gap_events: gap_events.into_iter().take(50).collect(),
                }
            })
            .collect();

        let mut stale_events: Vec<StaleEvent> = Vec::new();
        let mut prev_zeroed = false;
        for t in &o.ticks {
            if t.zeroed {
                match stale_events.last_mut() {
                    Some(e) if prev_zeroed && e.reason == t.safety => {
                        e.end_s = rel(t.t_ns);
                        e.ticks += 1;
                    }
                    _ => stale_events.push(StaleEvent {
                        start_s: rel(t.t_ns),
                        end_s: rel(t.t_ns),
                        ticks: 1,
                        reason: t.safety.clone(),
                    }),
                }
            }
            prev_zeroed = t.zeroed;
        }

        Report {
            bag: bag.to_owned(),
            node: node.to_owned(),
            schedule: o.schedule.clone(),
            bag_s: o.bag_s(),
            messages_in: o.messages_in,
            messages_out: o.messages_out,
            ticks: o.ticks.len(),
            damage: o.damage.clone(),
            unchecked: o.unchecked.clone(),
            agreement: agreement(&flat),
            segments,
            live_check,
            hist_v: histogram(&rep_v, &rec_v, s.limits[0], s.bins),
            hist_omega: histogram(&rep_w, &rec_w, s.limits[1], s.bins),
            off_recording: off_recording_rate(&rec, &rep, s.limits),
            inputs,
            zeroed_ticks: o.ticks.iter().filter(|t| t.zeroed).count(),
            stale_events,
            input_errors: o.input_errors.len(),
            first_input_errors: o
                .input_errors
                .iter()
                .take(20)
                .map(|(t, topic, e)| format!("{:.3} s {topic}: {e}", rel(*t)))
                .collect(),
            tick_errors: o.tick_errors.len(),
        }
    }
}

impl Timing {
    /// Compute-time statistics of a replay.
    pub fn of(o: &ReplayOutcome) -> Self {
        let mut ms: Vec<f64> = o.compute_ns.iter().map(|&n| n as f64 * 1e-6).collect();
        ms.sort_by(f64::total_cmp);
        let bag_s = o.bag_s();
        Timing {
            ticks: ms.len(),
            mean_ms: if ms.is_empty() {
                f64::NAN
            } else {
                ms.iter().sum::<f64>() / ms.len() as f64
            },
            p50_ms: percentile(&ms, 0.5),
            p99_ms: percentile(&ms, 0.99),
            max_ms: ms.last().copied().unwrap_or(f64::NAN),
            wall_s: o.wall_s,
            bag_s,
            realtime_factor: if o.wall_s > 0.0 {
                bag_s / o.wall_s
            } else {
                f64::INFINITY
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agreement_of_identical_commands_is_exact_and_correlated() {
        let p: Vec<_> = (0..10)
            .map(|i| {
                let c = [0.1 * f64::from(i), -0.2 * f64::from(i)];
                (c, c)
            })
            .collect();
        let a = agreement(&p).expect("pairs");
        assert_eq!(
            (a.rmse_v_m_s, a.rmse_omega_rad_s, a.identical),
            (0.0, 0.0, 10)
        );
        assert!((a.corr_v.expect("corr") - 1.0).abs() < 1e-12);
        let off: Vec<_> = p.iter().map(|(a, b)| (*a, [b[0] + 0.3, b[1]])).collect();
        let b = agreement(&off).expect("pairs");
        assert!((b.rmse_v_m_s - 0.3).abs() < 1e-12 && b.identical == 0);
    }

    #[test]
    fn histogram_puts_out_of_range_values_in_the_end_bins() {
        let h = histogram(&[-5.0, 0.0, 5.0], &[], 1.0, 4);
        assert_eq!(h.replayed, vec![1, 0, 1, 1]);
    }
}
