use crate::error::{GeometryError, Result};

/// A z-depth map in metres (or the data set's units), row-major. Values that are 0 or not
/// finite are invalid.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    width: u32,
    height: u32,
    values: Vec<f32>,
}

impl DepthMap {
    pub fn new(width: u32, height: u32, values: Vec<f32>) -> Result<Self> {
        if values.len() != width as usize * height as usize {
            return Err(GeometryError::DepthLength { got: values.len(), w: width, h: height });
        }
        Ok(Self { width, height, values })
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    pub fn values(&self) -> &[f32] {
        &self.values
    }

    pub fn into_values(self) -> Vec<f32> {
        self.values
    }

    /// Depth at (u, v) if valid.
    #[inline]
    pub fn get(&self, u: u32, v: u32) -> Option<f32> {
        let d = self.values[v as usize * self.width as usize + u as usize];
        (d.is_finite() && d > 0.0).then_some(d)
    }

    pub fn valid_count(&self) -> usize {
        self.values.iter().filter(|d| d.is_finite() && **d > 0.0).count()
    }

    /// Errors unless the map is `width × height`.
    pub fn check_size(&self, width: u32, height: u32) -> Result<()> {
        if (self.width, self.height) != (width, height) {
            return Err(GeometryError::DepthSize {
                got_w: self.width,
                got_h: self.height,
                want_w: width,
                want_h: height,
            });
        }
        Ok(())
    }
}
