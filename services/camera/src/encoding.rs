//! Turning source pixels into the `Frame` message in the configured encoding.
//! JPEG files are passed through untouched: re-encoding would cost time and quality.

use std::io::Cursor;

use rpf_proto::{Frame, PixelEncoding};

use crate::config::{CameraConfig, FrameEncoding};
use crate::source::{Pixels, SourceFrame};
use crate::CameraError;

/// Encodes packed RGB as JPEG at `quality`.
pub fn encode_jpeg(width: u32, height: u32, rgb: &[u8], quality: u8) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(rgb.len() / 8);
    let (w, h) = (u16::try_from(width).map_err(|_| "too wide")?, u16::try_from(height).map_err(|_| "too tall")?);
    jpeg_encoder::Encoder::new(&mut out, quality).encode(rgb, w, h, jpeg_encoder::ColorType::Rgb).map_err(|e| e.to_string())?;
    Ok(out)
}

/// Decodes a JPEG to packed RGB.
pub fn decode_jpeg(bytes: &[u8]) -> Result<(u32, u32, Vec<u8>), String> {
    let img = image::ImageReader::with_format(Cursor::new(bytes), image::ImageFormat::Jpeg).decode().map_err(|e| e.to_string())?.into_rgb8();
    Ok((img.width(), img.height(), img.into_raw()))
}

/// Packed RGB of a frame, checked against the size its header states: the one
/// decoder every consumer of frames uses.
pub fn frame_rgb(frame: &Frame) -> Result<Vec<u8>, String> {
    // A frame without pixels is well-formed bincode, but every crop of it would index nothing.
    if frame.width == 0 || frame.height == 0 {
        return Err(format!("frame {}×{} has no pixels", frame.width, frame.height));
    }
    let want = frame.width as usize * frame.height as usize * 3;
    match frame.encoding {
        PixelEncoding::Rgb8 if frame.data.len() == want => Ok(frame.data.clone()),
        PixelEncoding::Rgb8 => Err(format!("RGB frame {}×{} has {} bytes, expected {want}", frame.width, frame.height, frame.data.len())),
        PixelEncoding::Jpeg => {
            let (w, h, rgb) = decode_jpeg(&frame.data).map_err(|e| format!("JPEG frame does not decode: {e}"))?;
            if (w, h) != (frame.width, frame.height) {
                return Err(format!("JPEG frame is {w}×{h} but its header says {}×{}", frame.width, frame.height));
            }
            Ok(rgb)
        }
    }
}

pub fn to_message(frame: SourceFrame, seq: u64, source: &str, config: &CameraConfig) -> Result<Frame, CameraError> {
    let err = |reason: String| CameraError::Encode { source_name: source.to_string(), index: frame.index, reason };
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
            assert!(e.contains("no pixels"), "{e}");
        }
        assert_eq!(frame_rgb(&frame(1, 1, vec![1, 2, 3])).unwrap(), vec![1, 2, 3]);
    }
}
