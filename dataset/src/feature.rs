//! What one step of a dataset holds: named features of a few kinds.

use serde_json::{json, Value as Json};

/// The kind and shape of a feature.
#[derive(Clone, Debug, PartialEq)]
pub enum FeatureKind {
    /// An RGB image (PNG bytes), height x width x 3.
    Image {
        /// Rows.
        height: u32,
        /// Columns.
        width: u32,
    },
    /// A fixed-length float32 vector with named entries.
    Vector(Vec<String>),
    /// One float32.
    Float,
    /// One int64.
    Int,
    /// One boolean.
    Bool,
}

/// A named feature of every step.
#[derive(Clone, Debug, PartialEq)]
pub struct Feature {
    /// Column name, LeRobot style (`observation.images.wrist45`, `action`).
    pub name: String,
    /// Kind and shape.
    pub kind: FeatureKind,
}

impl Feature {
    /// A feature called `name` of kind `kind`.
    pub fn new(name: &str, kind: FeatureKind) -> Self {
        Self {
            name: name.to_string(),
            kind,
        }
    }

    /// Components its statistics have (an image's are per colour channel).
    pub fn stats_dim(&self) -> usize {
        match &self.kind {
            FeatureKind::Image { .. } => 3,
            FeatureKind::Vector(n) => n.len(),
            _ => 1,
        }
    }

    /// Its entry in `meta/info.json`'s `features`.
    pub fn info(&self) -> Json {
        match &self.kind {
            FeatureKind::Image { height, width } => json!({
                "dtype": "image", "shape": [height, width, 3], "names": ["height", "width", "channels"]
            }),
            FeatureKind::Vector(names) => {
                json!({"dtype": "float32", "shape": [names.len()], "names": names})
            }
            FeatureKind::Float => json!({"dtype": "float32", "shape": [1], "names": null}),
            FeatureKind::Int => json!({"dtype": "int64", "shape": [1], "names": null}),
            FeatureKind::Bool => json!({"dtype": "bool", "shape": [1], "names": null}),
        }
    }
}

/// One feature's value at one step.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    /// An RGB8 image, row-major; stored as PNG.
    Rgb {
        /// Columns.
        width: u32,
        /// Rows.
        height: u32,
        /// `width * height * 3` bytes.
        data: Vec<u8>,
    },
    /// A float vector.
    Vector(Vec<f32>),
    /// A float.
    Float(f32),
    /// An integer.
    Int(i64),
    /// A boolean.
    Bool(bool),
}

impl Value {
    /// Whether this value fits `kind` (shapes of vectors included).
    pub fn fits(&self, kind: &FeatureKind) -> bool {
        match (self, kind) {
            (
                Value::Rgb {
                    width,
                    height,
                    data,
                },
                FeatureKind::Image {
                    height: h,
                    width: w,
                },
            ) => width == w && height == h && data.len() == (*w as usize) * (*h as usize) * 3,
            (Value::Vector(v), FeatureKind::Vector(n)) => v.len() == n.len(),
            (Value::Float(_), FeatureKind::Float)
            | (Value::Int(_), FeatureKind::Int)
            | (Value::Bool(_), FeatureKind::Bool) => true,
            _ => false,
        }
    }
}
