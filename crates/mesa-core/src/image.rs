//! A minimal owned RGB8 image, so that `mesa-core` needs no image crate.

use crate::{CoreError, Size};

/// An owned, row-major, interleaved RGB8 raster.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    size: Size,
    data: Vec<u8>,
}

impl RgbImage {
    /// Wraps `data` (length `3·w·h`).
    pub fn from_raw(width: u32, height: u32, data: Vec<u8>) -> Result<Self, CoreError> {
        if data.len() != 3 * width as usize * height as usize {
            return Err(CoreError::BufferSize {
                got: data.len(),
                width,
                height,
            });
        }
        Ok(Self {
            size: Size::new(width, height),
            data,
        })
    }
    /// A black image.
    pub fn black(width: u32, height: u32) -> Self {
        Self {
            size: Size::new(width, height),
            data: vec![0; 3 * width as usize * height as usize],
        }
    }
    /// Size in pixels.
    pub fn size(&self) -> Size {
        self.size
    }
    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.size.width
    }
    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.size.height
    }
    /// The interleaved bytes.
    pub fn as_raw(&self) -> &[u8] {
        &self.data
    }
    /// The interleaved bytes, mutable.
    pub fn as_raw_mut(&mut self) -> &mut [u8] {
        &mut self.data
    }
    /// Consumes the image, returning its bytes.
    pub fn into_raw(self) -> Vec<u8> {
        self.data
    }
    /// The pixel at `(x, y)`; `None` outside.
    pub fn get(&self, x: u32, y: u32) -> Option<[u8; 3]> {
        if x >= self.size.width || y >= self.size.height {
            return None;
        }
        let i = 3 * (y as usize * self.size.width as usize + x as usize);
        Some([self.data[i], self.data[i + 1], self.data[i + 2]])
    }
    /// Sets the pixel at `(x, y)`; ignored outside.
    pub fn put(&mut self, x: u32, y: u32, rgb: [u8; 3]) {
        if x < self.size.width && y < self.size.height {
            let i = 3 * (y as usize * self.size.width as usize + x as usize);
            self.data[i..i + 3].copy_from_slice(&rgb);
        }
    }
}
