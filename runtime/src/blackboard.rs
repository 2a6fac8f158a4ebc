//! The blackboard: encoder features per (encoder, camera, frame id), published by the host's
//! encoder services and read by plugins through their hardware handle. A camera may be encoded
//! by more than one encoder (the route's and a selector's own), so features are kept per
//! encoder; a plugin that asks by camera alone gets the first encoder's by name.

use std::collections::{BTreeMap, VecDeque};

use tether_skill_api::Features;

/// Frames kept per camera: enough for a selector that looks a few frames back.
pub const FRAMES_KEPT: usize = 8;

/// Encoder features by (camera, encoder), newest last.
#[derive(Debug, Default, Clone)]
pub struct Blackboard {
    cameras: BTreeMap<(String, String), VecDeque<Features>>,
}

impl Blackboard {
    /// Publishes the features that `encoder` computed of `camera`'s frame `frame_id`, captured
    /// at `time` (the backend's clock), dropping the oldest beyond `FRAMES_KEPT`. Frame ids
    /// must grow; an older one is ignored.
    pub fn publish(
        &mut self,
        encoder: &str,
        camera: &str,
        frame_id: u64,
        time: f64,
        data: Vec<f32>,
    ) {
        let q = self
            .cameras
            .entry((camera.to_string(), encoder.to_string()))
            .or_default();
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

    /// The latest features of `camera` from the first encoder (by name) that encodes it, or
    /// those of `frame_id` if still kept.
    pub fn get(&self, camera: &str, frame_id: Option<u64>) -> Option<Features> {
        let (_, q) = self
            .cameras
            .range((camera.to_string(), String::new())..)
            .next()
            .filter(|((c, _), _)| c == camera)?;
        Self::pick(q, frame_id)
    }

    /// The latest features of `camera` from `encoder`, or those of `frame_id` if still kept.
    pub fn get_from(&self, encoder: &str, camera: &str, frame_id: Option<u64>) -> Option<Features> {
        let q = self
            .cameras
            .get(&(camera.to_string(), encoder.to_string()))?;
        Self::pick(q, frame_id)
    }

    fn pick(q: &VecDeque<Features>, frame_id: Option<u64>) -> Option<Features> {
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
            b.publish("encoder", "wrist45", id, 0.2 * id as f64, vec![id as f32]);
        }
        b.publish("encoder", "wrist45", 3, 0.6, vec![-1.0]);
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

    #[test]
    fn keeps_each_encoders_features_of_one_camera_apart() {
        let mut b = Blackboard::default();
        b.publish("selector_encoder", "wrist225", 4, 0.8, vec![2.0, 2.0]);
        b.publish("encoder", "wrist225", 4, 0.8, vec![1.0]);
        b.publish("encoder", "wrist45", 4, 0.8, vec![3.0]);
        let data = |f: Option<Features>| f.map(|f| f.data);
        assert_eq!(
            data(b.get_from("encoder", "wrist225", None)),
            Some(vec![1.0])
        );
        assert_eq!(
            data(b.get_from("selector_encoder", "wrist225", Some(4))),
            Some(vec![2.0, 2.0])
        );
        assert_eq!(
            data(b.get("wrist225", None)),
            Some(vec![1.0]),
            "by camera alone: the first encoder by name"
        );
        assert_eq!(data(b.get("wrist45", None)), Some(vec![3.0]));
        assert!(b.get_from("selector_encoder", "wrist45", None).is_none());
        assert!(b.get("wrist2", None).is_none(), "no prefix match");
    }
}
