//! Camera frames to an encoder's input tensor, as its manifest says.

use crate::manifest::ImageSpec;
use crate::model::NamedTensor;
use crate::InferenceError;

/// One RGB8 frame, row-major HWC.
#[derive(Clone, Copy, Debug)]
pub struct Frame<'a> {
    /// Width (pixels).
    pub width: u32,
    /// Height (pixels).
    pub height: u32,
    /// `width * height * 3` bytes.
    pub rgb: &'a [u8],
}

/// Stacks `frames` into one NCHW float tensor named `input`, scaled and normalised per `spec`:
/// one encoder call for every camera of a control step.
pub fn batch_frames(
    model: &str,
    input: &str,
    spec: &ImageSpec,
    frames: &[Frame<'_>],
) -> Result<NamedTensor, InferenceError> {
    let (h, w) = (spec.height as usize, spec.width as usize);
    let plane = h * w;
    let mut data = vec![0f32; frames.len() * 3 * plane];
    for (n, f) in frames.iter().enumerate() {
        if f.width as usize != w || f.height as usize != h || f.rgb.len() != plane * 3 {
            return Err(InferenceError::BadInput {
                model: model.to_string(),
                reason: format!(
                    "frame {n} is {}x{} ({} bytes), the encoder takes {w}x{h} RGB; render the cameras at the model's resolution",
                    f.width,
                    f.height,
                    f.rgb.len()
                ),
            });
        }
        let out = &mut data[n * 3 * plane..(n + 1) * 3 * plane];
        for (p, px) in f.rgb.chunks_exact(3).enumerate() {
            for c in 0..3 {
                out[c * plane + p] = (px[c] as f32 * spec.scale - spec.mean[c]) / spec.std[c];
            }
        }
    }
    Ok(NamedTensor {
        name: input.to_string(),
        shape: vec![frames.len() as i64, 3, h as i64, w as i64],
        data,
    })
}
