//! Image helpers shared by the services, in one place:
//!
//! - [`encoding`]: JPEG in and out, and `Frame` messages to packed RGB (camera, perception, reid);
//! - [`rgb`]: packed RGB images, bilinear resizing and sampling as OpenCV does it (perception's detector and keypoints);
//! - [`patch`]: a person's box cut from a frame and resampled to the extractor's input (reid);
//! - [`reference`]: the same resamplers written plainly, the specification the fast ones are tested against.

pub mod encoding;
pub mod patch;
pub mod reference;
pub mod rgb;
