//! A tensor is a storage buffer with a shape; its memory returns to the pool
//! when the last handle drops.

use std::sync::Arc;

use super::pool::Allocation;
use super::recorder::TexelMirror;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DType {
    F32,
    U32,
    I32,
}

impl DType {
    pub fn size(self) -> usize {
        4
    }
}

#[derive(Clone)]
pub struct Tensor {
    pub(crate) alloc: Arc<Allocation>,
    shape: Vec<usize>,
    dtype: DType,
    /// A constant's texels (`Gpu::upload_constant`, or `Gpu::upload_texels`
    /// where they are its only copy), which texel bindings of it read in
    /// place of a per-pass copy.
    pub(crate) texels: Option<Arc<TexelMirror>>,
}

impl std::fmt::Debug for Tensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Tensor({:?}, {:?}, buffer #{})", self.dtype, self.shape, self.alloc.id)
    }
}

impl Tensor {
    pub(crate) fn new(alloc: Arc<Allocation>, shape: Vec<usize>, dtype: DType) -> Tensor {
        Tensor { alloc, shape, dtype, texels: None }
    }
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }
    pub fn dtype(&self) -> DType {
        self.dtype
    }
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }
    /// Bytes the tensor's elements occupy (the buffer may be rounded up).
    pub fn bytes(&self) -> u64 {
        (self.numel() * self.dtype.size()) as u64
    }
    pub fn buffer(&self) -> &wgpu::Buffer {
        &self.alloc.buffer
    }
    /// Stable identity of the underlying buffer.
    pub fn buffer_id(&self) -> u64 {
        self.alloc.id
    }
    /// Size of dimension `i`, counting from the end when negative.
    pub fn dim(&self, i: isize) -> usize {
        let n = self.shape.len() as isize;
        self.shape[if i < 0 { (n + i) as usize } else { i as usize }]
    }
    /// The first `n` entries along dimension 0, same memory: a buffer sized
    /// for the most a shape can need serves every smaller use of it.
    pub fn leading(&self, n: usize) -> Option<Tensor> {
        let mut shape = self.shape.clone();
        (!shape.is_empty() && n <= shape[0]).then(|| {
            shape[0] = n;
            Tensor { alloc: self.alloc.clone(), shape, dtype: self.dtype, texels: self.texels.clone() }
        })
    }
    /// Same memory, another shape with the same element count.
    pub fn reshape(&self, shape: &[usize]) -> Option<Tensor> {
        (shape.iter().product::<usize>() == self.numel()).then(|| Tensor {
            alloc: self.alloc.clone(),
            shape: shape.to_vec(),
            dtype: self.dtype,
            texels: self.texels.clone(),
        })
    }
}
