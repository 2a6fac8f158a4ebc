//! `route_scripted`: the paper's scripted insertion baseline. Waypoints relative to the clip
//! pose, then a Gaussian wiggle around the press point. It never looks at the cable. The
//! paper gave it the true clip pose; it asks the backend for that privileged capability and
//! falls back to the clip estimate where it is refused (a real robot).

use serde::Deserialize;
use tether_skill_api::{
    export_plugin, ClipEstimate, Hardware, Pose, Primitive, SkillError, Status,
};

/// Configuration (`[primitives.route_scripted]`).
#[derive(Debug, Clone, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Ask for the true clip pose (simulator only).
    pub use_true_pose: bool,
    /// Waypoints in the clip frame (x along the slot, m): above the slot, then the press point.
    pub waypoints: Vec<[f64; 3]>,
    /// Number of wiggle moves around the last waypoint.
    pub wiggles: u32,
    /// Standard deviation of the wiggle (m).
    pub wiggle_sigma: f64,
}

impl Default for Config {
    fn default() -> Self {
        // Above the slot 4.5 cm past the clip, down to it, then drawn 3 cm along the slot: the
        // paper's description of its scripted baseline, not the best scripted strategy
        // (docs/experiments.md compares three).
        Self {
            use_true_pose: true,
            waypoints: vec![[0.045, 0.0, 0.03], [0.045, 0.0, 0.003], [0.075, 0.0, 0.003]],
            wiggles: 6,
            wiggle_sigma: 0.004,
        }
    }
}

/// The scripted route primitive: one move per tick.
pub struct RouteScripted {
    config: Config,
    clip: Option<ClipEstimate>,
    step: usize,
}

impl RouteScripted {
    fn at(clip: &ClipEstimate, p: [f64; 3]) -> Pose {
        let (s, c) = clip.yaw.sin_cos();
        Pose::from_xyz_yaw(
            clip.position[0] + c * p[0] - s * p[1],
            clip.position[1] + s * p[0] + c * p[1],
            p[2],
            clip.yaw,
        )
    }
}

impl Primitive for RouteScripted {
    const NAME: &'static str = "route_scripted";
    const DESCRIPTION: &'static str =
        "scripted insertion: waypoints relative to the clip pose, then a Gaussian wiggle";
    type Config = Config;

    fn new(config: Config) -> Result<Self, SkillError> {
        if config.waypoints.is_empty() {
            return Err(
                SkillError::config("route_scripted: waypoints must not be empty")
                    .at_key("waypoints"),
            );
        }
        Ok(Self {
            config,
            clip: None,
            step: 0,
        })
    }

    fn start(&mut self, hw: &mut Hardware<'_>) -> Result<(), SkillError> {
        let i = hw.current_clip();
        let estimate = hw
            .clip(i)
            .ok_or_else(|| SkillError::unavailable(format!("route_scripted: no clip {i}")))?;
        self.clip = Some(if self.config.use_true_pose {
            hw.privileged_clip_pose(i).unwrap_or(estimate)
        } else {
            estimate
        });
        self.step = 0;
        Ok(())
    }

    fn tick(&mut self, hw: &mut Hardware<'_>) -> Result<Status, SkillError> {
        let clip = self
            .clip
            .ok_or_else(|| SkillError::other("route_scripted: ticked before start"))?;
        let c = &self.config;
        let n = c.waypoints.len();
        let last = c.waypoints[n - 1];
        let target = if self.step < n {
            c.waypoints[self.step]
        } else if self.step < n + c.wiggles as usize {
            let s = c.wiggle_sigma;
            [
                last[0] + s * hw.random_normal(),
                last[1] + s * hw.random_normal(),
                (last[2] + 0.5 * s * hw.random_normal()).max(0.001),
            ]
        } else if self.step == n + c.wiggles as usize {
            last
        } else {
            return Ok(Status::Succeeded);
        };
        self.step += 1;
        hw.move_to(Self::at(&clip, target))?;
        Ok(Status::Running)
    }
}

export_plugin! { primitives: [RouteScripted], selectors: [] }
