//! Pixels on the wire: JPEG in and out, and the one decoder of `Frame`
//! messages every consumer uses (checked against the size the header states).

use std::io::Cursor;

use rpf_proto::{Frame, PixelEncoding};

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
