//! Roll/pitch levelling from an IMU orientation.
//!
//! The grid is robot-centric but gravity-aligned: with `R_wb` the orientation of base_link in
//! the IMU's world frame, written `R_wb = Rz(ψ)·R_l` with `R_l` yaw-free, a base_link point maps
//! to the grid frame as `p_grid = R_l·p_base = Rz(-ψ)·R_wb·p_base`. The grid frame thus keeps
//! base_link's origin and heading (the robot still looks along +x) while its z is along
//! gravity, so height bands slice the crop horizontally when the robot pitches on a furrow.
use glam::{DMat3, DQuat, EulerRot, Mat3A};
use phantom_msgs::Quaternion;

use super::error::GridError;

/// How far a quaternion's norm may be from 1 before it is refused rather than normalized.
/// Drivers send unit quaternions to within float noise; anything further off is a fault.
const MAX_NORM_ERROR: f64 = 0.1;

/// The rotation base_link → grid frame for one scan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Levelling {
    rotation: Mat3A,
}

impl Default for Levelling {
    fn default() -> Self {
        Self::NONE
    }
}

impl Levelling {
    /// No levelling: the grid frame is base_link (flat ground, or no IMU).
    pub const NONE: Self = Self {
        rotation: Mat3A::IDENTITY,
    };

    /// From the robot's roll and pitch (rad, URDF convention), e.g. from a simulator's state.
    pub fn from_roll_pitch(roll_rad: f64, pitch_rad: f64) -> Self {
        Self::from_yaw_free(DMat3::from_euler(EulerRot::ZYX, 0.0, pitch_rad, roll_rad))
    }

    /// From the orientation of the IMU frame in its world frame (`sensor_msgs/Imu`
    /// `orientation`, gravity-aligned, any heading) and the IMU's mount in base_link
    /// (roll, pitch, yaw, rad). The heading is discarded.
    pub fn from_imu(
        orientation: &Quaternion,
        imu_mount_rpy_rad: [f64; 3],
    ) -> Result<Self, GridError> {
        let Quaternion { x, y, z, w } = *orientation;
        let bad = |reason| GridError::BadOrientation { x, y, z, w, reason };
        if ![x, y, z, w].iter().all(|c| c.is_finite()) {
            return Err(bad("non-finite component"));
        }
        let q = DQuat::from_xyzw(x, y, z, w);
        let norm = q.length();
        if (norm - 1.0).abs() > MAX_NORM_ERROR {
            return Err(bad("norm is not 1"));
        }
        let q_wi = q / norm;
        let [r, p, yw] = imu_mount_rpy_rad;
        let q_bi = DQuat::from_euler(EulerRot::ZYX, yw, p, r);
        // R_wb = R_wi · R_ib = R_wi · R_biᵀ.
        let r_wb = DMat3::from_quat(q_wi * q_bi.conjugate());
        // Heading of the body x axis projected on the horizontal plane. Well defined unless
        // the robot points straight up or down, where any heading is as good as another.
        let heading = r_wb.x_axis.y.atan2(r_wb.x_axis.x);
        Ok(Self::from_yaw_free(DMat3::from_rotation_z(-heading) * r_wb))
    }

    fn from_yaw_free(r: DMat3) -> Self {
        Self {
            rotation: r.as_mat3().into(),
        }
    }

    /// The rotation base_link → grid frame.
    pub fn rotation(&self) -> Mat3A {
        self.rotation
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3A;

    fn quat(q: DQuat) -> Quaternion {
        Quaternion {
            x: q.x,
            y: q.y,
            z: q.z,
            w: q.w,
        }
    }

    #[test]
    fn heading_is_discarded() {
        let l = Levelling::from_imu(&quat(DQuat::from_rotation_z(1.3)), [0.0; 3]).expect("unit");
        assert!(l.rotation().abs_diff_eq(Mat3A::IDENTITY, 1e-6));
    }

    #[test]
    fn pitch_is_removed_with_heading() {
        // Nose up by 0.2 rad while heading 2 rad: a point 1 m ahead of the robot along its
        // x axis is sin(0.2) m above the ground in the grid frame, and still straight ahead.
        let q = DQuat::from_euler(EulerRot::ZYX, 2.0, -0.2, 0.0);
        let l = Levelling::from_imu(&quat(q), [0.0; 3]).expect("unit");
        let p = l.rotation() * Vec3A::X;
        assert!(
            (p - Vec3A::new(0.2f32.cos(), 0.0, 0.2f32.sin())).length() < 1e-6,
            "{p}"
        );
    }

    #[test]
    fn imu_mount_is_undone() {
        // IMU mounted yawed 90° on a level robot: the body is still level.
        let mount = [0.0, 0.0, std::f64::consts::FRAC_PI_2];
        let q_wi = DQuat::from_rotation_z(std::f64::consts::FRAC_PI_2);
        let l = Levelling::from_imu(&quat(q_wi), mount).expect("unit");
        assert!(l.rotation().abs_diff_eq(Mat3A::IDENTITY, 1e-6));
        // IMU mounted rolled 90°, robot level: the IMU reads a 90° roll, the body is level.
        let mount = [std::f64::consts::FRAC_PI_2, 0.0, 0.0];
        let q_wi = DQuat::from_rotation_x(std::f64::consts::FRAC_PI_2);
        let l = Levelling::from_imu(&quat(q_wi), mount).expect("unit");
        assert!(l.rotation().abs_diff_eq(Mat3A::IDENTITY, 1e-6));
    }

    #[test]
    fn bad_quaternions_are_refused() {
        let zero = Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 0.0,
        };
        assert!(matches!(
            Levelling::from_imu(&zero, [0.0; 3]),
            Err(GridError::BadOrientation { .. })
        ));
        let nan = Quaternion {
            w: f64::NAN,
            ..zero
        };
        assert!(Levelling::from_imu(&nan, [0.0; 3]).is_err());
    }
}
