//! A minimal work cell for tests of the host and of plugins against it: stage targets from
//! `[[clips]]` tables (`x`, `y`, `yaw_deg`, m and degrees), no backend but the host's `null`.

use serde::Deserialize;
use tether_skill_api::ClipEstimate;

use crate::backend::Backend;
use crate::task::{Task, WorkCell};
use crate::validate::{Checker, Key, Problem};

/// Stage targets as points on the table; nothing else.
#[derive(Debug, Clone, Copy, Default)]
pub struct PointCell;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Point {
    x: f64,
    y: f64,
    yaw_deg: f64,
}

impl WorkCell for PointCell {
    fn name(&self) -> &'static str {
        "point"
    }

    fn tables(&self) -> &'static [&'static str] {
        &["clips"]
    }

    fn read(&self, task: &Task) -> Result<Vec<ClipEstimate>, Vec<Problem>> {
        let points: Vec<Point> = crate::validate::table(&task.file.cell, "clips")
            .map_err(|p| vec![p])?
            .unwrap_or_default();
        let mut c = Checker::default();
        c.name("clips", |c| {
            for (i, p) in points.iter().enumerate() {
                c.at(Key::Index(i), |c| {
                    c.num("x", p.x, -1.0..=1.0, "m");
                    c.num("y", p.y, -1.0..=1.0, "m");
                    c.num("yaw_deg", p.yaw_deg, -360.0..=360.0, "degrees");
                })
            }
        });
        let problems = c.into_problems();
        if !problems.is_empty() {
            return Err(problems);
        }
        Ok(points
            .iter()
            .map(|p| ClipEstimate {
                position: [p.x, p.y, 0.0],
                yaw: p.yaw_deg.to_radians(),
                marker: [255, 0, 0],
            })
            .collect())
    }

    fn schema(&self) -> serde_json::Value {
        serde_json::json!({ "properties": { "clips": { "type": "array" } } })
    }

    fn advance_on(&self) -> Vec<String> {
        vec!["next".into()]
    }

    fn backends(&self) -> &'static [&'static str] {
        &[]
    }

    fn open_backend(&self, _: &str, _: &Task, _: u64) -> Option<Result<Box<dyn Backend>, String>> {
        None
    }
}

/// A task of `n` point targets 10 cm apart with the host's defaults, running `selector`.
pub fn point_task(n: usize, selector: &str) -> Task {
    let mut text = String::new();
    for i in 0..n {
        text += &format!(
            "[[clips]]\nx = {:.2}\ny = 0.0\nyaw_deg = 0.0\n",
            -0.2 + 0.1 * i as f64
        );
    }
    text += &format!("[selector]\nname = {selector:?}\n");
    match Task::parse(std::path::Path::new("point.toml"), &text, &PointCell) {
        Ok(t) => t,
        Err(e) => panic!("the point task is valid: {e}"),
    }
}
