//! Depth images as the features read them: millimetres, invalid and outside pixels read as d_max.

/// A depth image in millimetres (0 = invalid), read with bounds checks: what training uses.
#[derive(Debug, Clone, Copy)]
pub struct DepthView<'a> {
    pub width: u32,
    pub height: u32,
    pub depth_mm: &'a [u16],
}

impl DepthView<'_> {
    /// Depth at (x, y) in millimetres; invalid or outside the image reads `d_max`.
    #[inline(always)]
    pub fn read(&self, x: i32, y: i32, d_max: u16) -> u16 {
        if x < 0 || y < 0 || x >= self.width as i32 || y >= self.height as i32 {
            return d_max;
        }
        let d = self.depth_mm[y as usize * self.width as usize + x as usize];
        if d == 0 || d > d_max { d_max } else { d }
    }
}

/// A depth image copied into a buffer with a border of `pad` pixels that reads `d_max`, with
/// invalid pixels replaced by `d_max`, so that inference needs no bounds checks.
#[derive(Debug, Clone)]
pub struct PaddedDepth {
    pub width: u32,
    pub height: u32,
    pub pad: u32,
    /// Row length of the padded buffer.
    pub stride: usize,
    pub data: Vec<u16>,
    pub d_max: u16,
}

impl PaddedDepth {
    /// An empty padded buffer for images of this size.
    pub fn new(width: u32, height: u32, pad: u32, d_max: u16) -> Self {
        let stride = (width + 2 * pad) as usize;
        PaddedDepth {
            width,
            height,
            pad,
            stride,
            data: vec![d_max; stride * (height + 2 * pad) as usize],
            d_max,
        }
    }

    /// Copies a frame in (it must have `width * height` pixels).
    pub fn fill(&mut self, depth_mm: &[u16]) {
        let (w, p) = (self.width as usize, self.pad as usize);
        for (y, row) in depth_mm.chunks_exact(w).enumerate() {
            let start = (y + p) * self.stride + p;
            let d_max = self.d_max;
            for (dst, &d) in self.data[start..start + w].iter_mut().zip(row) {
                *dst = if d == 0 || d > d_max { d_max } else { d };
            }
        }
    }

    /// Index of image pixel (x, y) in `data`.
    #[inline(always)]
    pub fn index(&self, x: u32, y: u32) -> usize {
        (y + self.pad) as usize * self.stride + (x + self.pad) as usize
    }
}
