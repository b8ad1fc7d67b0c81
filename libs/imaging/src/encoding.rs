//! Pixels on the wire: JPEG in and out, and the one decoder of `Frame`
//! messages every consumer uses (checked against the size the header states).

use std::io::Cursor;

use rpf_proto::{Frame, PixelEncoding};

/// Why pixels could not be encoded or decoded.
#[derive(Debug, thiserror::Error)]
pub enum PixelError {
    #[error("{width}×{height} is larger than JPEG allows (65535 per side)")]
    TooLargeForJpeg { width: u32, height: u32 },
    #[error("JPEG encoding")]
    JpegEncode(#[from] jpeg_encoder::EncodingError),
    #[error("JPEG does not decode")]
    JpegDecode(#[source] image::ImageError),
    #[error("frame {width}×{height} has no pixels")]
    NoPixels { width: u32, height: u32 },
    #[error("RGB frame {width}×{height} has {bytes} bytes, expected {expected}")]
    RgbSize { width: u32, height: u32, bytes: usize, expected: usize },
    #[error("JPEG frame is {decoded_width}×{decoded_height} but its header says {width}×{height}")]
    JpegSize { decoded_width: u32, decoded_height: u32, width: u32, height: u32 },
}

/// Encodes packed RGB as JPEG at `quality`.
pub fn encode_jpeg(width: u32, height: u32, rgb: &[u8], quality: u8) -> Result<Vec<u8>, PixelError> {
    let mut out = Vec::with_capacity(rgb.len() / 8);
    let too_large = || PixelError::TooLargeForJpeg { width, height };
    let (w, h) = (u16::try_from(width).map_err(|_| too_large())?, u16::try_from(height).map_err(|_| too_large())?);
    jpeg_encoder::Encoder::new(&mut out, quality).encode(rgb, w, h, jpeg_encoder::ColorType::Rgb)?;
    Ok(out)
}

/// Decodes a JPEG to packed RGB.
pub fn decode_jpeg(bytes: &[u8]) -> Result<(u32, u32, Vec<u8>), PixelError> {
    let img = image::ImageReader::with_format(Cursor::new(bytes), image::ImageFormat::Jpeg).decode().map_err(PixelError::JpegDecode)?.into_rgb8();
    Ok((img.width(), img.height(), img.into_raw()))
}

/// Packed RGB of a frame, checked against the size its header states: the one
/// decoder every consumer of frames uses.
pub fn frame_rgb(frame: &Frame) -> Result<Vec<u8>, PixelError> {
    let (width, height) = (frame.width, frame.height);
    // A frame without pixels is well-formed bincode, but every crop of it would index nothing.
    if width == 0 || height == 0 {
        return Err(PixelError::NoPixels { width, height });
    }
    let expected = width as usize * height as usize * 3;
    match frame.encoding {
        PixelEncoding::Rgb8 if frame.data.len() == expected => Ok(frame.data.clone()),
        PixelEncoding::Rgb8 => Err(PixelError::RgbSize { width, height, bytes: frame.data.len(), expected }),
        PixelEncoding::Jpeg => {
            let (decoded_width, decoded_height, rgb) = decode_jpeg(&frame.data)?;
            if (decoded_width, decoded_height) != (width, height) {
                return Err(PixelError::JpegSize { decoded_width, decoded_height, width, height });
            }
            Ok(rgb)
        }
    }
}
