//! Turning source pixels into the `Frame` message in the configured encoding.
//! JPEG files are passed through untouched: re-encoding would cost time and quality.

use rpf_proto::{Frame, PixelEncoding};

use crate::config::{CameraConfig, FrameEncoding};
use crate::source::{Pixels, SourceFrame};
use crate::CameraError;

pub use rpf_imaging::encoding::{decode_jpeg, encode_jpeg, frame_rgb};

pub fn to_message(frame: SourceFrame, seq: u64, source: &str, config: &CameraConfig) -> Result<Frame, CameraError> {
    let err = |e| CameraError::Encode { source_name: source.to_string(), index: frame.index, source: e };
    let (width, height, encoding, data) = match (frame.pixels.clone(), config.encoding) {
        (Pixels::Jpeg { width, height, data }, FrameEncoding::Jpeg) => (width, height, PixelEncoding::Jpeg, data),
        (Pixels::Jpeg { data, .. }, FrameEncoding::Raw) => {
            let (w, h, rgb) = decode_jpeg(&data).map_err(err)?;
            (w, h, PixelEncoding::Rgb8, rgb)
        }
        (Pixels::Rgb { width, height, data }, FrameEncoding::Jpeg) => {
            let jpeg = encode_jpeg(width, height, &data, config.jpeg_quality).map_err(err)?;
            (width, height, PixelEncoding::Jpeg, jpeg)
        }
        (Pixels::Rgb { width, height, data }, FrameEncoding::Raw) => (width, height, PixelEncoding::Rgb8, data),
    };
    Ok(Frame { seq, source_index: frame.index, source: source.to_string(), width, height, encoding, data })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jpeg_round_trip_keeps_size_and_roughly_the_pixels() {
        let (w, h) = (64u32, 32u32);
        let rgb: Vec<u8> = (0..w * h).flat_map(|i| [(i % 256) as u8, 128, (255 - i % 256) as u8]).collect();
        let jpeg = encode_jpeg(w, h, &rgb, 95).unwrap();
        let (w2, h2, back) = decode_jpeg(&jpeg).unwrap();
        assert_eq!((w2, h2), (w, h));
        let mean_err: f64 = rgb.iter().zip(&back).map(|(a, b)| (*a as f64 - *b as f64).abs()).sum::<f64>() / rgb.len() as f64;
        assert!(mean_err < 8.0, "mean abs error {mean_err}");
    }

    #[test]
    fn a_frame_without_pixels_is_an_error_not_an_empty_image() {
        let frame = |width, height, data: Vec<u8>| Frame { seq: 0, source_index: 0, source: "t".into(), width, height, encoding: PixelEncoding::Rgb8, data };
        for (w, h) in [(0, 0), (0, 4), (4, 0)] {
            let e = frame_rgb(&frame(w, h, vec![])).unwrap_err();
            assert!(matches!(e, rpf_imaging::encoding::PixelError::NoPixels { .. }), "{e}");
        }
        assert_eq!(frame_rgb(&frame(1, 1, vec![1, 2, 3])).unwrap(), vec![1, 2, 3]);
    }
}
