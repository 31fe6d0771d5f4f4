//! The searched side of NSO: a cloud's index and normals, without a second copy of its
//! points (the index holds its own, laid out for searching).

use crate::camera::Camera;
use crate::cells::{check_pixel_list, check_pixels, CellGrid, CellOverlap};
use crate::cloud::SurfaceCloud;
use crate::error::Result;
use crate::neighbours::CloudIndex;
use crate::nso::{overlap_onto, overlaps_onto_many, search_onto_many, summed, DirectedOverlap, NsoParams};
use crate::Point3;

/// A cloud ready to be searched for neighbours: y in NSO(x→y).
#[derive(Debug, Clone)]
pub struct IndexedSurface {
    index: CloudIndex,
    /// One per indexed point, in the cloud's order (empty when built without normals).
    normals: Vec<Point3>,
    len: usize,
    /// The row-major pixel of each indexed point (empty for clouds not from a depth map),
    /// and the depth map's width and height: where per-cell overlaps put each neighbour.
    pixels: Vec<u32>,
    size: (u32, u32),
}

impl IndexedSurface {
    /// Indexes `cloud`, seen by `camera` when it came from a depth map ([`CloudIndex::build`]);
    /// keeps its normals and drops its points.
    pub fn new(cloud: SurfaceCloud, camera: &Camera) -> Self {
        let index = CloudIndex::build(&cloud, camera);
        Self {
            index,
            len: cloud.points.len(),
            normals: cloud.normals,
            pixels: cloud.pixels,
            size: (camera.width, camera.height),
        }
    }

    pub fn index(&self) -> &CloudIndex {
        &self.index
    }

    /// How many points are indexed.
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Bytes held on the heap.
    pub fn heap_bytes(&self) -> usize {
        self.index.heap_bytes()
            + self.normals.capacity() * std::mem::size_of::<Point3>()
            + self.pixels.capacity() * std::mem::size_of::<u32>()
    }

    /// NSO(x→self): the overlap of `x`'s points onto this surface.
    pub fn overlap_of(&self, x: &SurfaceCloud, params: &NsoParams) -> Result<DirectedOverlap> {
        overlap_onto(x, &self.normals, self.len, &self.index, params)
    }

    /// NSO(x→self) for every x of `xs`: bit for bit [`IndexedSurface::overlap_of`] of each,
    /// faster for many clouds, whose points are searched together in the order the index
    /// prefers (where they land in this surface's image). Parallel.
    pub fn overlaps_of(&self, xs: &[&SurfaceCloud], params: &NsoParams) -> Result<Vec<DirectedOverlap>> {
        overlaps_onto_many(xs, &self.normals, self.len, &self.index, params)
    }

    /// [`IndexedSurface::overlaps_of`] with each overlap accounted per cell of `grid`
    /// ([`crate::cells`]): each x of `xs` is a cloud of a depth map of the given width and
    /// height, and this surface must come from a depth map too. The overlaps are bit for bit
    /// those of [`IndexedSurface::overlaps_of`].
    pub fn cell_overlaps_of(
        &self,
        xs: &[(&SurfaceCloud, (u32, u32))],
        params: &NsoParams,
        grid: CellGrid,
    ) -> Result<Vec<CellOverlap>> {
        for &(x, (w, h)) in xs {
            check_pixels(x, w, h)?;
        }
        let (yw, yh) = self.size;
        check_pixel_list(&self.pixels, self.len, yw, yh)?;
        let clouds: Vec<&SurfaceCloud> = xs.iter().map(|(x, _)| *x).collect();
        let mut out = Vec::with_capacity(xs.len());
        search_onto_many(
            &clouds,
            &self.normals,
            self.len,
            &self.index,
            params,
            true,
            |x, weights, found| {
                let (w, h) = xs[out.len()].1;
                let mut source = vec![0.0f64; grid.cells()];
                let mut target = vec![0.0f64; grid.cells()];
                for ((&weight, &j), &p) in weights.iter().zip(found).zip(&x.pixels) {
                    if !weight.is_nan() {
                        source[grid.cell_of(p, w, h)] += weight;
                        target[grid.cell_of(self.pixels[j as usize], yw, yh)] += weight;
                    }
                }
                out.push(CellOverlap { overlap: summed(weights, x.len()), source, target });
            },
        )?;
        Ok(out)
    }
}
