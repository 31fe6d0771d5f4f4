//! The searched side of NSO: a cloud's index and normals, without a second copy of its
//! points (the index holds its own, laid out for searching).

use crate::camera::Camera;
use crate::cloud::SurfaceCloud;
use crate::error::Result;
use crate::neighbours::CloudIndex;
use crate::nso::{overlap_onto, overlaps_onto_many, DirectedOverlap, NsoParams};
use crate::Point3;

/// A cloud ready to be searched for neighbours: y in NSO(x→y).
#[derive(Debug, Clone)]
pub struct IndexedSurface {
    index: CloudIndex,
    /// One per indexed point, in the cloud's order (empty when built without normals).
    normals: Vec<Point3>,
    len: usize,
}

impl IndexedSurface {
    /// Indexes `cloud`, seen by `camera` when it came from a depth map ([`CloudIndex::build`]);
    /// keeps its normals and drops its points.
    pub fn new(cloud: SurfaceCloud, camera: &Camera) -> Self {
        let index = CloudIndex::build(&cloud, camera);
        Self { index, len: cloud.points.len(), normals: cloud.normals }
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
        self.index.heap_bytes() + self.normals.capacity() * std::mem::size_of::<Point3>()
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
}
