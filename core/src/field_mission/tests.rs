//! The phase machine, driven tick by tick with hand-made inputs.
use super::*;
use crate::expert::TurnDirection;
use crate::route::Pose2;
use crate::row_change_route::RowChangeRouteSettings;
use crate::safety::VelocityCommand;
use std::f64::consts::PI;

const TICK: u64 = 100_000_000;

use super::stems::rows_reaching as rows_to;

fn pose(x: f64, y: f64, yaw: f64) -> Pose2 {
    Pose2 {
        x_m: x,
        y_m: y,
        yaw_rad: yaw,
    }
}

struct Run {
    m: FieldMission,
    t: u64,
}

impl Run {
    fn new(s: FieldMissionSettings) -> Self {
        Self {
            m: FieldMission::new(s, RowChangeRouteSettings::default()).expect("valid"),
            t: 0,
        }
    }

    fn tick(&mut self, p: Pose2, view: StemView, cmd_v: f64) -> MissionStep {
        self.t += TICK;
        self.m.step(&MissionInput {
            t_ns: self.t,
            pose: Some(p),
            stems: Some(&view),
            stale: None,
            ood: Some(false),
            cmd: VelocityCommand::new(cmd_v, 0.0),
        })
    }

    /// Drives 3 m down the first row, to its end (stems 0.25 m ahead): the row change
    /// starts at (3.05, 0) facing +x.
    fn drive_to_row_change(&mut self) {
        self.drive_row(0.0, 3.0);
        self.tick(pose(3.0, 0.0, 0.0), rows_to(0.25), 0.5);
        self.tick(pose(3.05, 0.0, 0.0), rows_to(0.25), 0.5);
        assert_eq!(self.m.phase(), Phase::RowChange);
    }

    /// Drives along +x from x0 to x1 in 5 cm ticks, rows reaching 1.5 m ahead (no end).
    fn drive_row(&mut self, x0: f64, x1: f64) {
        let mut x = x0;
        while x < x1 {
            let step = self.tick(pose(x, 0.0, 0.0), rows_to(1.44), 0.5);
            assert_eq!(step.drive, Drive::RowPolicy, "at x {x}: {step:?}");
            x += 0.05;
        }
    }
}

#[test]
fn a_serpentine_row_end_turn_next_row_the_other_way_and_stop_at_the_last_end() {
    let s = FieldMissionSettings {
        rows: 3,
        first_turn: TurnDirection::Right,
        skip: 1,
        ..FieldMissionSettings::default()
    };
    let mut r = Run::new(s);
    r.drive_row(0.0, 5.0);
    // The row ends: stems reach 0.3 m ahead; confirmed on the second tick.
    assert_eq!(
        r.tick(pose(5.0, 0.0, 0.0), rows_to(0.25), 0.5).drive,
        Drive::RowPolicy
    );
    let step = r.tick(pose(5.05, 0.0, 0.0), rows_to(0.25), 0.5);
    assert_eq!(step.drive, Drive::RowChangePolicy);
    let start = step.route_start.expect("the route is fixed at the row end");
    assert_eq!(start.settings.direction, TurnDirection::Right);
    assert!(
        (start.settings.row_spacing_m - 2.0 * 0.76).abs() < 1e-12,
        "skip 1"
    );
    assert!((start.settings.row_end_ahead_m - 0.25).abs() < 1e-12);
    assert_eq!(r.m.status().row, 0);
    assert!(matches!(
        step.events[0],
        MissionEvent::RowEnd { row: 0, .. }
    ));
    assert_eq!(r.m.status().phase, Phase::RowChange);
    // Through the turn to the route's goal (1.52 m to the right, 0.75 m back from the start).
    let goal =
        *r.m.route()
            .expect("route")
            .waypoints()
            .last()
            .expect("goal");
    assert!(
        (goal[0] - 4.3).abs() < 1e-9 && (goal[1] + 1.52).abs() < 1e-9,
        "{goal:?}"
    );
    for w in r.m.route().expect("route").waypoints().to_vec() {
        let step = r.tick(pose(w[0], w[1], std::f64::consts::PI), rows_to(1.44), 0.3);
        if step.drive == Drive::RowPolicy {
            assert!(matches!(
                step.events[0],
                MissionEvent::RowEntered { row: 1, .. }
            ));
        }
    }
    let st = r.m.status();
    assert_eq!((st.phase, st.row, st.corridor), (Phase::Row, 1, 2));
    assert_eq!(st.turn, TurnDirection::Left, "the turns alternate");
    assert_eq!(st.row_distance_m, 0.0);
    // Row 1 (heading −x) to its end, a left turn, row 2 to its end: done.
    let mut x = 4.3;
    while x > 0.0 {
        assert_eq!(
            r.tick(pose(x, -1.52, std::f64::consts::PI), rows_to(1.44), 0.5)
                .drive,
            Drive::RowPolicy
        );
        x -= 0.05;
    }
    r.tick(pose(0.0, -1.52, std::f64::consts::PI), rows_to(0.2), 0.5);
    let step = r.tick(pose(-0.05, -1.52, std::f64::consts::PI), rows_to(0.2), 0.5);
    assert_eq!(
        step.route_start.expect("route").settings.direction,
        TurnDirection::Left
    );
    for w in r.m.route().expect("route").waypoints().to_vec() {
        r.tick(pose(w[0], w[1], 0.0), rows_to(1.44), 0.3);
    }
    assert_eq!(r.m.status().row, 2);
    // Row 2 ends only past 70 % of the first row's 5.05 m.
    let mut x = 0.75;
    while x < 4.2 {
        let step = r.tick(pose(x, -3.04, 0.0), rows_to(0.25), 0.5);
        assert_eq!(step.drive, Drive::RowPolicy, "3.5 m into the row at x {x}");
        x += 0.05;
    }
    r.tick(pose(4.3, -3.04, 0.0), rows_to(0.25), 0.5);
    let step = r.tick(pose(4.35, -3.04, 0.0), rows_to(0.25), 0.5);
    assert_eq!(step.drive, Drive::Stop);
    assert!(step.route_start.is_none(), "no turn after the last row");
    assert!(matches!(
        step.events.last(),
        Some(MissionEvent::Done { .. })
    ));
    assert_eq!(r.m.phase(), Phase::Done);
    assert_eq!(
        r.tick(pose(4.1, -3.04, 0.0), rows_to(1.44), 0.0).drive,
        Drive::Stop
    );
    assert_eq!(r.m.status().interventions, 0);
    assert!(r.m.status().distance_m > 10.0);
}

#[test]
fn a_gap_in_both_rows_before_the_minimum_distance_is_not_a_row_end() {
    let mut r = Run::new(FieldMissionSettings::default());
    r.drive_row(0.0, 1.0);
    for k in 0..5 {
        let x = 1.0 + 0.05 * f64::from(k);
        assert_eq!(
            r.tick(pose(x, 0.0, 0.0), rows_to(0.2), 0.5).drive,
            Drive::RowPolicy
        );
    }
}

#[test]
fn stuck_backs_off_realigns_retries_and_a_second_failure_waits_for_a_person() {
    let mut r = Run::new(FieldMissionSettings::default());
    r.drive_row(0.0, 1.0);
    // Commanded 0.5 m/s, not moving, turned 0.3 rad off the row's axis.
    let stuck_at = pose(1.0, 0.1, 0.3);
    let mut step = r.tick(stuck_at, rows_to(1.44), 0.5);
    let mut n = 0;
    while step.drive == Drive::RowPolicy {
        step = r.tick(stuck_at, rows_to(1.44), 0.5);
        n += 1;
        assert!(n < 40, "stuck never detected");
    }
    assert_eq!(n, 30, "3 s at 10 Hz");
    assert!(matches!(step.events[0], MissionEvent::Recovering { .. }));
    assert_eq!(
        step.drive,
        Drive::Scripted(VelocityCommand::new(-0.15, 0.0)),
        "back off"
    );
    assert_eq!(r.m.status().phase, Phase::Recovery);
    assert!(r.m.status().reason.expect("why").starts_with("stuck"));
    // Backing off 0.3 m, then turning toward the axis (yaw 0: clockwise).
    let mut x = 1.0;
    loop {
        x -= 0.05;
        let s = r.tick(pose(x, 0.1, 0.3), rows_to(1.44), -0.15);
        if s.drive != Drive::Scripted(VelocityCommand::new(-0.15, 0.0)) {
            assert_eq!(s.drive, Drive::Scripted(VelocityCommand::new(0.0, -0.4)));
            break;
        }
    }
    assert!((x - 0.7).abs() < 0.06, "backed off 0.3 m, at {x}");
    let step = r.tick(pose(x, 0.1, 0.02), rows_to(1.44), 0.0);
    assert_eq!(step.drive, Drive::RowPolicy, "aligned: retry");
    assert_eq!(step.events, vec![MissionEvent::Retrying]);
    // Stuck again within 3 m: a wait for a person, logged with position and reason.
    let at = pose(0.9, 0.1, 0.0);
    let mut step = r.tick(at, rows_to(1.44), 0.5);
    while step.drive == Drive::RowPolicy {
        step = r.tick(at, rows_to(1.44), 0.5);
    }
    assert_eq!(step.drive, Drive::Stop);
    let st = r.m.status();
    assert_eq!(
        (st.phase, st.recoveries, st.interventions),
        (Phase::Waiting, 1, 1)
    );
    let i = st.last_intervention.expect("logged");
    assert_eq!(
        (i.x_m, i.y_m, i.row, i.phase.as_str()),
        (0.9, 0.1, 0, "row")
    );
    assert!(i.reason.starts_with("stuck"), "{i:?}");
    // It waits until resumed.
    assert_eq!(r.tick(at, rows_to(1.44), 0.0).drive, Drive::Stop);
    let ev = r.m.resume(r.t, &at);
    assert_eq!(ev, vec![MissionEvent::Resumed]);
    assert_eq!(r.tick(at, rows_to(1.44), 0.0).drive, Drive::RowPolicy);
}

#[test]
fn a_failure_long_after_the_retry_gets_the_recovery_again() {
    let mut s = FieldMissionSettings::default();
    s.proximity.max_ticks = 3;
    let mut r = Run::new(s);
    r.drive_row(0.0, 1.0);
    let close = StemView {
        rows_too_close: true,
        ..rows_to(1.44)
    };
    let proximity = |r: &mut Run, x: f64| -> MissionStep {
        let mut step = r.tick(pose(x, 0.0, 0.0), close, 0.5);
        while step.drive == Drive::RowPolicy {
            step = r.tick(pose(x, 0.0, 0.0), close, 0.5);
        }
        step
    };
    let step = proximity(&mut r, 1.0);
    assert!(
        matches!(&step.events[0], MissionEvent::Recovering { reason, .. } if reason.contains("too close"))
    );
    // Back off and retry (already aligned).
    let mut x = 1.0;
    while r.m.phase() == Phase::Recovery {
        x -= 0.05;
        r.tick(pose(x, 0.0, 0.0), rows_to(1.44), -0.15);
    }
    r.drive_row(x, x + 3.5);
    let step = proximity(&mut r, x + 3.5);
    assert!(matches!(step.events[0], MissionEvent::Recovering { .. }));
    assert_eq!(r.m.status().recoveries, 2);
    assert_eq!(r.m.status().interventions, 0);
}

#[test]
fn a_lost_row_and_an_ood_streak_fail_the_row() {
    let mut r = Run::new(FieldMissionSettings::default());
    r.drive_row(0.0, 1.0);
    let mut x = 1.0;
    let mut step = r.tick(pose(x, 0.0, 0.0), StemView::default(), 0.5);
    while step.drive == Drive::RowPolicy {
        x += 0.05;
        step = r.tick(pose(x, 0.0, 0.0), StemView::default(), 0.5);
    }
    assert!(
        (x - 2.5).abs() < 0.06,
        "lost after 1.5 m without stems, at {x}"
    );
    assert!(r
        .m
        .status()
        .reason
        .expect("why")
        .starts_with("lost the row"));

    let mut r = Run::new(FieldMissionSettings::default());
    r.drive_row(0.0, 1.0);
    let mut n = 0;
    loop {
        r.t += TICK;
        n += 1;
        let step = r.m.step(&MissionInput {
            t_ns: r.t,
            pose: Some(pose(1.0 + 0.05 * f64::from(n), 0.0, 0.0)),
            stems: Some(&rows_to(1.44)),
            stale: None,
            ood: Some(true),
            cmd: VelocityCommand::new(0.5, 0.0),
        });
        if step.drive != Drive::RowPolicy {
            break;
        }
    }
    assert_eq!(n, 10);
    assert!(r
        .m
        .status()
        .reason
        .expect("why")
        .contains("out-of-distribution"));
}

#[test]
fn a_row_change_that_strays_or_times_out_fails() {
    let mut r = Run::new(FieldMissionSettings::default());
    r.drive_to_row_change();
    // 1.2 m off the route, to the right.
    r.tick(pose(3.5, -1.2, 0.0), rows_to(1.44), 0.3);
    assert_eq!(r.m.phase(), Phase::Recovery);
    assert!(r.m.status().reason.expect("why").starts_with("strayed"));

    let mut r = Run::new(FieldMissionSettings::default());
    r.drive_to_row_change();
    // Creeping along the exit leg (moving, so not stuck) for 40 s.
    let mut k = 0;
    while r.m.phase() == Phase::RowChange {
        k += 1;
        r.tick(
            pose(3.05 + 0.001 * f64::from(k), 0.0, 0.0),
            rows_to(1.44),
            0.05,
        );
        assert!(k < 500);
    }
    assert_eq!(k, 400);
    assert!(r.m.status().reason.expect("why").contains("timed out"));
}

#[test]
fn regression_a_row_change_that_turns_too_wide_into_the_row_beyond_is_the_wrong_row() {
    // Measured in MuJoCo (grass, the robot turning at 0.37 of the commanded yaw rate): the
    // half circle came out twice as wide and the robot drove 4 m down the row beyond the next
    // one, which is never more than one row spacing (0.76 m) from the route, so straying
    // (1 m) did not see it.
    let mut r = Run::new(FieldMissionSettings::default());
    r.drive_to_row_change();
    // Wide over the headland, then back toward the rows 1.52 m to the left of the row left:
    // the mouth of the next row is at (3.3, 0.76).
    r.tick(pose(4.0, 1.4, 2.5), rows_to(1.44), 0.3);
    r.tick(pose(3.4, 1.52, PI), rows_to(1.44), 0.3);
    assert_eq!(r.m.phase(), Phase::RowChange, "{:?}", r.m.status());
    r.tick(pose(2.9, 1.52, PI), rows_to(1.44), 0.3);
    assert_eq!(r.m.phase(), Phase::Recovery);
    assert!(r.m.status().reason.expect("why").contains("wrong row"));
    // Centred in the next row instead, the same place along it is no failure.
    let mut r = Run::new(FieldMissionSettings::default());
    r.drive_to_row_change();
    r.tick(pose(3.0, 0.8, PI), rows_to(1.44), 0.3);
    assert_eq!(r.m.phase(), Phase::RowChange, "{:?}", r.m.status());
}

#[test]
fn stale_inputs_hold_still_resume_by_themselves_and_wait_for_a_person_when_they_stay_stale() {
    let mut r = Run::new(FieldMissionSettings::default());
    r.drive_row(0.0, 1.0);
    let stale = |r: &mut Run| {
        r.t += TICK;
        r.m.step(&MissionInput {
            t_ns: r.t,
            pose: Some(pose(1.0, 0.0, 0.0)),
            stems: Some(&rows_to(1.44)),
            stale: Some("cloud stale (0.6 s)"),
            ood: None,
            cmd: VelocityCommand::ZERO,
        })
    };
    assert_eq!(stale(&mut r).drive, Drive::Stop);
    let st = r.m.status();
    assert_eq!(st.phase, Phase::Holding);
    assert_eq!(st.reason.as_deref(), Some("cloud stale (0.6 s)"));
    assert_eq!(
        r.tick(pose(1.0, 0.0, 0.0), rows_to(1.44), 0.0).drive,
        Drive::RowPolicy
    );
    assert_eq!(r.m.status().interventions, 0);
    // Stale for 5 s: an intervention.
    let mut n = 0;
    while stale(&mut r).events.is_empty() {
        n += 1;
    }
    assert_eq!(n, 50);
    let st = r.m.status();
    assert_eq!((st.phase, st.interventions), (Phase::Waiting, 1));
    assert!(st
        .last_intervention
        .expect("logged")
        .reason
        .contains("cloud stale"));
    // Before any input at all, the mission holds and says why.
    let mut m = FieldMission::new(
        FieldMissionSettings::default(),
        RowChangeRouteSettings::default(),
    )
    .expect("valid");
    let step = m.step(&MissionInput {
        t_ns: 1,
        pose: None,
        stems: None,
        stale: None,
        ood: None,
        cmd: VelocityCommand::ZERO,
    });
    assert_eq!(step.drive, Drive::Stop);
    assert_eq!(m.status().reason.as_deref(), Some("no odometry yet"));
}

#[test]
fn regression_inputs_stale_during_a_recovery_retry_the_phase_with_its_detectors_reset() {
    let mut s = FieldMissionSettings::default();
    s.proximity.max_ticks = 3;
    let mut r = Run::new(s);
    r.drive_row(0.0, 4.0);
    let close = StemView {
        rows_too_close: true,
        ..rows_to(1.44)
    };
    for _ in 0..3 {
        r.tick(pose(4.0, 0.0, 0.0), close, 0.5);
    }
    assert_eq!(r.m.phase(), Phase::Recovery);
    r.t += TICK;
    r.m.step(&MissionInput {
        t_ns: r.t,
        pose: Some(pose(4.0, 0.0, 0.0)),
        stems: Some(&rows_to(1.44)),
        stale: Some("cloud is stale (0.3 s old)"),
        ood: None,
        cmd: VelocityCommand::ZERO,
    });
    assert_eq!(r.m.phase(), Phase::Holding);
    // Inputs back, a stem still close on this one tick: a retry, not a second recovery.
    let step = r.tick(pose(4.0, 0.0, 0.0), close, 0.0);
    assert!(step.events.contains(&MissionEvent::Retrying), "{step:?}");
    assert_eq!(step.drive, Drive::RowPolicy);
    let st = r.m.status();
    assert_eq!(
        (st.phase, st.recoveries, st.interventions),
        (Phase::Row, 1, 0)
    );
}

#[test]
fn the_recovery_recentres_toward_the_corridors_centre_line_as_the_grid_sees_it() {
    let mut s = FieldMissionSettings::default();
    s.proximity.max_ticks = 1;
    let mut r = Run::new(s);
    r.drive_row(0.0, 1.0);
    // Aligned by odometry, but the grid sees the rows 0.1 rad to the left and the centre line
    // 0.2 m to the right: face the centre line 1 m ahead, atan2(−0.2, 1) + 0.1 ≈ −0.097 rad.
    let seen = StemView {
        rows_too_close: true,
        row_heading_rad: Some(0.1),
        centre_offset_m: Some(-0.2),
        ..rows_to(1.44)
    };
    let step = r.tick(pose(1.0, 0.0, 0.0), seen, 0.5);
    assert!(matches!(step.events[0], MissionEvent::Recovering { .. }));
    let mut x = 1.0;
    let mut step = step;
    while step.drive == Drive::Scripted(VelocityCommand::new(-0.15, 0.0)) {
        x -= 0.05;
        step = r.tick(pose(x, 0.0, 0.0), seen, -0.15);
    }
    assert_eq!(step.drive, Drive::Scripted(VelocityCommand::new(0.0, -0.4)));
    // Turned until the grid sees the target straight ahead: retry.
    let facing = StemView {
        row_heading_rad: Some(0.197),
        centre_offset_m: Some(-0.2),
        rows_too_close: false,
        ..seen
    };
    let step = r.tick(pose(x, 0.0, -0.1), facing, 0.0);
    assert_eq!(step.drive, Drive::RowPolicy, "{step:?}");
}

#[test]
fn a_skip_that_makes_a_turn_wider_than_a_route_takes_is_refused_naming_it() {
    let s = FieldMissionSettings {
        skip: 3,
        ..FieldMissionSettings::default()
    };
    let e = FieldMission::new(s, RowChangeRouteSettings::default()).expect_err("refused");
    assert_eq!(e.field, "skip");
    assert!(e.reason.contains("3.04 m turn"), "{e}");
}
