//! Physical and numerical parameters, SI units throughout.

use serde::{Deserialize, Serialize};

/// The cord: the paper's 1/4-inch poly cord, about 1 m long.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct CordParams {
    /// Total length (m).
    pub length: f64,
    /// Diameter (m); collisions use half of it as the capsule radius.
    pub diameter: f64,
    /// Number of segments; their length must lie in [6.5 mm, 12 mm] (84 on 1 m: 11.9 mm).
    pub segments: usize,
    /// Mass per length (kg/m).
    pub linear_density: f64,
    /// Bending stiffness EI (N m^2).
    pub bending_stiffness: f64,
    /// Linear velocity damping (1/s).
    pub damping: f64,
    /// Static Coulomb friction coefficient against the table, clips and fingers.
    pub friction_static: f64,
    /// Kinetic Coulomb friction coefficient.
    pub friction_kinetic: f64,
    /// Length of each coloured marker section (m).
    pub marker_length: f64,
}

impl Default for CordParams {
    fn default() -> Self {
        Self {
            length: 1.0,
            diameter: 0.00635,
            segments: 84,
            linear_density: 0.04,
            bending_stiffness: 5e-4,
            damping: 1.0,
            friction_static: 0.6,
            friction_kinetic: 0.5,
            marker_length: 0.06,
        }
    }
}

impl CordParams {
    /// Rest length of one segment (m).
    pub fn segment_length(&self) -> f64 {
        self.length / self.segments as f64
    }

    /// Capsule radius (m).
    pub fn radius(&self) -> f64 {
        0.5 * self.diameter
    }
}

/// Clip geometry in the clip's own frame (x along the slot, z up), metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct ClipGeometry {
    /// Width of the slot between the jaws (m): the paper's 1 cm opening.
    pub opening: f64,
    /// Length of the jaws along the slot (m).
    pub length: f64,
    /// Thickness of each jaw across the slot (m).
    pub jaw_thickness: f64,
    /// Height of the jaws above the table (m).
    pub height: f64,
    /// Height of the lip's lower face above the table (m).
    pub lip_bottom: f64,
    /// Vertical size of the lip (m).
    pub lip_height: f64,
    /// Gap left between the two lips (m); narrower than the cord, so a cord must squeeze past.
    pub lip_gap: f64,
    /// Stiffness of the compliant lip against a cord pressed in from above (N/m): its top is
    /// chamfered, so the cord pushes it aside.
    pub lip_stiffness: f64,
    /// Stiffness of the lip against a cord pushing up from under it (N/m): a square shoulder,
    /// so a clipped cord stays clipped.
    pub lip_retention_stiffness: f64,
    /// Upward force (N) at which a clipped cord pushes the lips aside and leaves: the square
    /// shoulder under the lips holds it up to this, then yields. 6 N: above the 4 N the grasp
    /// can pull along the cord before it slides through the fingers (so working on the next
    /// clip cannot pull a routed cord out), below the 15 N that tears the cord out of them, and
    /// within what a printed snap-fit of this size gives (docs/experiments.md).
    pub pull_out_force: f64,
    /// Stiffness of the shoulder against a clipped cord pushing up (N/m), below that force.
    pub shoulder_stiffness: f64,
}

impl Default for ClipGeometry {
    fn default() -> Self {
        Self {
            opening: 0.010,
            length: 0.024,
            jaw_thickness: 0.008,
            height: 0.016,
            lip_bottom: 0.0095,
            lip_height: 0.003,
            lip_gap: 0.0058,
            lip_stiffness: 500.0,
            lip_retention_stiffness: 2000.0,
            pull_out_force: 6.0,
            shoulder_stiffness: 2.0e4,
        }
    }
}

/// Arm speed limits, as a Cartesian impedance controller would enforce them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct ArmLimits {
    /// Top linear speed of the TCP (m/s).
    pub max_speed: f64,
    /// Linear acceleration limit (m/s^2).
    pub max_accel: f64,
    /// Top yaw rate (rad/s).
    pub max_yaw_rate: f64,
    /// Yaw acceleration limit (rad/s^2).
    pub max_yaw_accel: f64,
    /// A twist command older than this (s) is dropped and the arm brakes: a lost controller
    /// must never leave the arm moving.
    pub twist_timeout: f64,
}

impl Default for ArmLimits {
    fn default() -> Self {
        Self {
            max_speed: 0.5,
            max_accel: 2.0,
            max_yaw_rate: 1.5,
            max_yaw_accel: 6.0,
            twist_timeout: 0.5,
        }
    }
}

/// The parallel gripper.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct GripperParams {
    /// Finger gap when open (m).
    pub open_width: f64,
    /// Finger speed, gap change per second (m/s).
    pub finger_speed: f64,
    /// Finger pad size along the pad (m).
    pub finger_width: f64,
    /// Finger thickness across the gap (m).
    pub finger_thickness: f64,
    /// Finger length above the tip (m).
    pub finger_length: f64,
    /// Tangential force above which the cord slides through the closed fingers (N).
    pub slip_force: f64,
    /// Torque about the pinch axis above which the cord turns between the pads (N m): about
    /// a 20 N pinch x friction 0.5 x a 2 mm contact radius.
    pub pinch_torque: f64,
    /// Force above which the cord is torn out of the fingers (N).
    pub release_force: f64,
    /// Stiffness of the grasp (N/m): fingers hold the cord compliantly, never rigidly.
    pub grasp_stiffness: f64,
}

impl Default for GripperParams {
    fn default() -> Self {
        Self {
            open_width: 0.04,
            finger_speed: 0.2,
            finger_width: 0.018,
            finger_thickness: 0.008,
            finger_length: 0.045,
            slip_force: 4.0,
            release_force: 15.0,
            pinch_torque: 0.02,
            grasp_stiffness: 2.0e4,
        }
    }
}

/// Numerical settings of the solver.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(deny_unknown_fields, default)]
pub struct SolverParams {
    /// Substep (s): 0.25 ms, where the scripted insertion's outcome rates agree with those at
    /// half the step (`tests/convergence.rs`; 0.5 ms did not, docs/experiments.md).
    pub substep: f64,
    /// Gravity (m/s^2), along -z.
    pub gravity: f64,
    /// Compliance of the distance constraints (m/N); a tiny value regularises the direct solve.
    pub distance_compliance: f64,
    /// Standard deviation of the position noise added at reset to break symmetry (m).
    pub initial_noise: f64,
}

impl Default for SolverParams {
    fn default() -> Self {
        Self {
            substep: 0.00025,
            gravity: 9.81,
            distance_compliance: 1e-8,
            initial_noise: 1e-4,
        }
    }
}
