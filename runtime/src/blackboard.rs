//! The blackboard: encoder features per (camera, frame id), published by the host's encoder
//! service and read by plugins through their hardware handle.

use std::collections::{BTreeMap, VecDeque};

use tether_skill_api::Features;

/// Frames kept per camera: enough for a selector that looks a few frames back.
pub const FRAMES_KEPT: usize = 8;

/// Encoder features by camera, newest last.
#[derive(Debug, Default, Clone)]
pub struct Blackboard {
    cameras: BTreeMap<String, VecDeque<Features>>,
}

impl Blackboard {
    /// Publishes the features of `camera`'s frame `frame_id`, captured at `time` (the
    /// backend's clock), dropping the oldest beyond `FRAMES_KEPT`. Frame ids must grow; an
    /// older one is ignored.
    pub fn publish(&mut self, camera: &str, frame_id: u64, time: f64, data: Vec<f32>) {
        let q = self.cameras.entry(camera.to_string()).or_default();
        if q.back().is_some_and(|f| f.frame_id >= frame_id) {
            return;
        }
        q.push_back(Features {
            camera: camera.into(),
            frame_id,
            time,
            data,
        });
        while q.len() > FRAMES_KEPT {
            q.pop_front();
        }
    }

    /// The latest features of `camera`, or those of `frame_id` if still kept.
    pub fn get(&self, camera: &str, frame_id: Option<u64>) -> Option<Features> {
        let q = self.cameras.get(camera)?;
        match frame_id {
            None => q.back().cloned(),
            Some(id) => q.iter().find(|f| f.frame_id == id).cloned(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_recent_frames_per_camera() {
        let mut b = Blackboard::default();
        for id in 1..=10u64 {
            b.publish("wrist45", id, 0.2 * id as f64, vec![id as f32]);
        }
        b.publish("wrist45", 3, 0.6, vec![-1.0]);
        assert_eq!(b.get("wrist45", None).map(|f| f.frame_id), Some(10));
        assert_eq!(b.get("wrist45", Some(2)), None, "older than the last eight");
        assert_eq!(
            b.get("wrist45", Some(3)).map(|f| f.data[0]),
            Some(3.0),
            "not overwritten by a stale publish"
        );
        assert_eq!(b.get("wrist45", Some(5)).map(|f| f.data[0]), Some(5.0));
        assert_eq!(
            b.get("wrist45", Some(5)).map(|f| f.time),
            Some(1.0),
            "a frame's features carry its capture time"
        );
        assert!(b.get("top", None).is_none());
    }
}
