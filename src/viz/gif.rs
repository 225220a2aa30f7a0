//! Animated GIF of an episode (image's GIF encoder), looping forever.

use super::error::VizError;
use crate::atomic_file::atomic_write;
use image::codecs::gif::{GifEncoder, Repeat};
use image::{Delay, Frame, RgbImage};
use std::path::Path;

/// Colour-quantiser speed of the encoder (1 = best, 30 = fastest); 10 is a good trade.
const SPEED: i32 = 10;

/// Encodes `frames` (all of one size) as a looping GIF, each shown `delay_ms`.
pub fn encode_gif(frames: &[RgbImage], delay_ms: u32) -> Result<Vec<u8>, VizError> {
    let enc = |e: image::ImageError| VizError::Encode {
        what: "GIF",
        detail: e.to_string(),
    };
    let Some(first) = frames.first() else {
        return Err(VizError::Encode {
            what: "GIF",
            detail: "no frames".into(),
        });
    };
    if let Some(f) = frames.iter().find(|f| f.dimensions() != first.dimensions()) {
        return Err(VizError::Encode {
            what: "GIF",
            detail: format!(
                "frames differ in size: {:?} and {:?}",
                first.dimensions(),
                f.dimensions()
            ),
        });
    }
    let mut bytes = Vec::new();
    {
        let mut encoder = GifEncoder::new_with_speed(&mut bytes, SPEED);
        encoder.set_repeat(Repeat::Infinite).map_err(enc)?;
        for f in frames {
            let rgba = image::DynamicImage::ImageRgb8(f.clone()).to_rgba8();
            encoder
                .encode_frame(Frame::from_parts(
                    rgba,
                    0,
                    0,
                    Delay::from_numer_denom_ms(delay_ms, 1),
                ))
                .map_err(enc)?;
        }
    }
    Ok(bytes)
}

/// Writes [`encode_gif`]'s output atomically.
pub fn write_gif(path: &Path, frames: &[RgbImage], delay_ms: u32) -> Result<(), VizError> {
    let bytes = encode_gif(frames, delay_ms)?;
    atomic_write(path, &bytes).map_err(|source| VizError::Write {
        path: path.display().to_string(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::AnimationDecoder;

    #[test]
    fn frames_decode_back_in_order() {
        let a = RgbImage::from_pixel(8, 6, image::Rgb([255, 0, 0]));
        let b = RgbImage::from_pixel(8, 6, image::Rgb([0, 0, 255]));
        let bytes = encode_gif(&[a, b], 500).unwrap();
        let dec = image::codecs::gif::GifDecoder::new(std::io::Cursor::new(bytes)).unwrap();
        let frames: Vec<_> = dec.into_frames().collect::<Result<_, _>>().unwrap();
        assert_eq!(frames.len(), 2);
        let p0 = frames[0].buffer().get_pixel(3, 3).0;
        let p1 = frames[1].buffer().get_pixel(3, 3).0;
        assert!(p0[0] > 200 && p0[2] < 50, "{p0:?}");
        assert!(p1[2] > 200 && p1[0] < 50, "{p1:?}");
        assert_eq!(frames[0].delay().numer_denom_ms(), (500, 1));
    }

    #[test]
    fn empty_or_mixed_sizes_are_errors() {
        assert!(encode_gif(&[], 100).is_err());
        let a = RgbImage::new(4, 4);
        let b = RgbImage::new(5, 4);
        assert!(encode_gif(&[a, b], 100).is_err());
    }
}
