//! `pickup`: grasp the cable at the current clip's coloured marker, found by thresholding the
//! top camera image (OpenCV, HSV) and ray-cast onto the table through the camera's
//! calibration at a fixed height. Images only, never the simulator's truth.

use serde::Deserialize;
use tether_marker_detect::{grasp_at_marker, GraspOutcome, GraspParams};
use tether_skill_api::{export_plugin, Hardware, Pose, Primitive, SkillError, StartBox, Status};

/// Configuration (`[primitives.pickup]`).
#[derive(Debug, Clone, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// How to find and grasp the marker.
    pub grasp: GraspParams,
    /// Height to lift the cable to after grasping (m).
    pub lift: f64,
    /// Then carry it to a start drawn from the route start box of the current clip (where the
    /// learned route's demonstrations start), instead of leaving it over the marker. Set it when
    /// the learned `route` follows: it never saw the cord shapes left over a marker. Off by
    /// default because it costs `route_scripted` (docs/experiments.md has both measurements).
    pub carry_to_route_start: bool,
    /// The route start box it carries to (the paper's by default).
    pub start_box: StartBox,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            grasp: GraspParams::default(),
            lift: 0.05,
            carry_to_route_start: false,
            start_box: StartBox::default(),
        }
    }
}

/// The pickup primitive (one tick: the whole scripted motion).
pub struct Pickup {
    config: Config,
}

impl Primitive for Pickup {
    const NAME: &'static str = "pickup";
    const DESCRIPTION: &'static str =
        "grasp the cable at the current clip's marker seen by the top camera";
    type Config = Config;

    fn new(config: Config) -> Result<Self, SkillError> {
        config.grasp.check()?;
        if !(0.0..=0.3).contains(&config.lift) {
            return Err(SkillError::config(format!(
                "pickup: lift {} m must be in 0-0.3 m",
                config.lift
            ))
            .at_key("lift"));
        }
        config.start_box.check("pickup")?;
        Ok(Self { config })
    }

    fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
        Ok(match grasp_at_marker(hw, &self.config.grasp)? {
            GraspOutcome::Holding(at, yaw) => {
                hw.move_to(Pose::from_xyz_yaw(at[0], at[1], self.config.lift, yaw))?;
                if self.config.carry_to_route_start {
                    if let Some(clip) = hw.clip(hw.current_clip()) {
                        let start = self.config.start_box.sample(&clip, hw);
                        hw.move_to(start)?;
                    }
                }
                Status::Succeeded
            }
            GraspOutcome::NotSeen(why) => Status::Failed(format!("pickup: {why}")),
            GraspOutcome::Missed(at) => Status::Failed(format!(
                "pickup: missed the cable at ({:.3}, {:.3})",
                at[0], at[1]
            )),
        })
    }
}

export_plugin! { primitives: [Pickup], selectors: [] }

#[cfg(test)]
mod tests {
    use super::*;
    use tether_skill_api::testing::build_primitive;

    #[test]
    fn an_empty_table_lifts_5_cm_and_leaves_the_cable_over_the_marker() {
        let p = build_primitive::<Pickup>("").expect("empty table is valid");
        assert_eq!(p.config.lift, 0.05);
        assert!(!p.config.carry_to_route_start);
        let p = build_primitive::<Pickup>("carry_to_route_start = true").expect("valid");
        assert!(p.config.carry_to_route_start);
    }

    #[test]
    fn a_lift_out_of_range_is_refused_naming_the_primitive() {
        let e = build_primitive::<Pickup>("lift = 1.5")
            .err()
            .expect("1.5 m is refused");
        assert!(e.to_string().contains("pickup: lift 1.5"), "{e}");
    }

    #[test]
    fn a_start_box_is_read_from_the_table_and_checked() {
        let p =
            build_primitive::<Pickup>("start_box = { ahead = 0.03, size = [0.02, 0.02, 0.01] }")
                .expect("valid");
        assert_eq!(p.config.start_box.ahead, 0.03);
        assert_eq!(p.config.start_box.height, StartBox::default().height);
        let e = build_primitive::<Pickup>("start_box = { size = [0.5, 0.1, 0.02] }")
            .err()
            .expect("a 50 cm edge is refused");
        assert!(e.to_string().contains("start_box"), "{e}");
        assert!(build_primitive::<Pickup>("start_box = { hight = 0.1 }").is_err());
    }

    #[test]
    fn a_grasp_clearance_is_off_by_default_and_checked() {
        let p = build_primitive::<Pickup>("").expect("valid");
        assert_eq!(p.config.grasp.clearance, 0.0);
        let p = build_primitive::<Pickup>("grasp = { clearance = 0.03 }").expect("valid");
        assert_eq!(p.config.grasp.clearance, 0.03);
        for bad in ["grasp = { clearance = -0.01 }", "grasp = { slide = 0.05 }"] {
            let e = build_primitive::<Pickup>(bad)
                .err()
                .unwrap_or_else(|| panic!("{bad} was accepted"));
            assert!(e.to_string().contains("grasp."), "{bad}: {e}");
        }
    }
}
