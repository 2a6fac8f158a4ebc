//! Running statistics per feature for `meta/stats.json` (LeRobot's mean/std/min/max/count).

use serde_json::{json, Value as Json};

/// Sums over every value seen of a feature with `dim` components.
#[derive(Clone, Debug)]
pub struct Running {
    count: u64,
    sum: Vec<f64>,
    sum_sq: Vec<f64>,
    min: Vec<f64>,
    max: Vec<f64>,
}

impl Running {
    /// Empty statistics of `dim` components.
    pub fn new(dim: usize) -> Self {
        Self {
            count: 0,
            sum: vec![0.0; dim],
            sum_sq: vec![0.0; dim],
            min: vec![f64::INFINITY; dim],
            max: vec![f64::NEG_INFINITY; dim],
        }
    }

    /// Observations added so far.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Adds one observation of every component.
    pub fn add(&mut self, v: &[f64]) {
        self.add_weighted(v, 1);
    }

    /// Adds components that already sum `n` samples each (`v` is their mean), with
    /// `sq` their mean square and `lo`/`hi` their extremes.
    pub fn add_summary(&mut self, n: u64, mean: &[f64], sq: &[f64], lo: &[f64], hi: &[f64]) {
        for i in 0..self.sum.len() {
            self.sum[i] += mean[i] * n as f64;
            self.sum_sq[i] += sq[i] * n as f64;
            self.min[i] = self.min[i].min(lo[i]);
            self.max[i] = self.max[i].max(hi[i]);
        }
        self.count += n;
    }

    fn add_weighted(&mut self, v: &[f64], n: u64) {
        for (i, x) in v.iter().enumerate().take(self.sum.len()) {
            self.sum[i] += x;
            self.sum_sq[i] += x * x;
            self.min[i] = self.min[i].min(*x);
            self.max[i] = self.max[i].max(*x);
        }
        self.count += n;
    }

    /// Its exact state (every sum as the bits of its `f64`), for a collection that resumes.
    pub fn state(&self) -> Json {
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<u64>>();
        json!({
            "count": self.count,
            "sum": bits(&self.sum),
            "sum_sq": bits(&self.sum_sq),
            "min": bits(&self.min),
            "max": bits(&self.max),
        })
    }

    /// Statistics of `dim` components back from [`Running::state`]; `None` if `state` is not one.
    pub fn from_state(state: &Json, dim: usize) -> Option<Self> {
        let floats = |key: &str| -> Option<Vec<f64>> {
            let v = state.get(key)?.as_array()?;
            let out: Option<Vec<f64>> = v.iter().map(|b| b.as_u64().map(f64::from_bits)).collect();
            out.filter(|o| o.len() == dim)
        };
        Some(Self {
            count: state.get("count")?.as_u64()?,
            sum: floats("sum")?,
            sum_sq: floats("sum_sq")?,
            min: floats("min")?,
            max: floats("max")?,
        })
    }

    /// The JSON LeRobot expects; `image` reshapes to per-channel `[3, 1, 1]`.
    pub fn to_json(&self, image: bool) -> Json {
        let n = self.count.max(1) as f64;
        let mean: Vec<f64> = self.sum.iter().map(|s| s / n).collect();
        let std: Vec<f64> = self
            .sum_sq
            .iter()
            .zip(&mean)
            .map(|(s, m)| (s / n - m * m).max(0.0).sqrt())
            .collect();
        let shape = |v: &[f64]| -> Json {
            if image {
                json!(v.iter().map(|x| json!([[x]])).collect::<Vec<_>>())
            } else {
                json!(v)
            }
        };
        json!({
            "mean": shape(&mean),
            "std": shape(&std),
            "min": shape(&self.min),
            "max": shape(&self.max),
            "count": [self.count],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_std() {
        let mut r = Running::new(2);
        for v in [[1.0, 10.0], [3.0, 10.0]] {
            r.add(&v);
        }
        let j = r.to_json(false);
        assert_eq!(j["mean"], json!([2.0, 10.0]));
        assert_eq!(j["std"], json!([1.0, 0.0]));
        assert_eq!(j["min"], json!([1.0, 10.0]));
        assert_eq!(j["count"], json!([2]));
    }

    #[test]
    fn state_round_trips_exactly() {
        let mut r = Running::new(2);
        for v in [[0.1, 1.0 / 3.0], [f64::MIN_POSITIVE, -7.25e-9]] {
            r.add(&v);
        }
        let back = Running::from_state(&r.state(), 2).expect("state");
        assert_eq!(back.to_json(false), r.to_json(false));
        assert_eq!(back.sum_sq, r.sum_sq);
        assert!(
            Running::from_state(&r.state(), 3).is_none(),
            "wrong dimension"
        );
        assert!(Running::from_state(&json!({"count": 1}), 2).is_none());
    }
}
