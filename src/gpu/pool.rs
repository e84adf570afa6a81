//! Buffer reuse: a dropped tensor's buffer waits in a free list keyed by its
//! rounded size, so a repeated pass with the same shapes allocates nothing new.
//!
//! A pass is recorded first and runs at its submit, so a tensor can be dropped
//! while a pass that uses it has yet to run. Its buffer is then held for those
//! passes: only the pass being recorded on the same thread may take it again
//! (its later commands run after the earlier ones), and it returns to the free
//! list for everyone once they have finished. Another thread's tensor could
//! otherwise take the buffer and write to it before the pass had read it.

use std::cell::RefCell;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, Weak};

use super::device::Counters;

/// Buffers are rounded to this many bytes so near-equal sizes share a list and
/// every size is a valid binding offset multiple.
const ROUND: u64 = 256;

#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
pub(crate) enum Kind {
    Storage,
    Staging,
}

/// One recorded pass, open until its submit has finished (or it is dropped
/// unsubmitted).
#[derive(Default)]
pub(crate) struct PassTag {
    done: AtomicBool,
}

pub(crate) type Pass = Arc<PassTag>;

impl PassTag {
    fn open(&self) -> bool {
        !self.done.load(Ordering::Acquire)
    }
}

thread_local! {
    /// The passes being recorded on this thread.
    static RECORDING: RefCell<Vec<Pass>> = const { RefCell::new(Vec::new()) };
}

/// A new pass, recorded on this thread until [`finish`].
pub(crate) fn begin() -> Pass {
    let pass = Pass::default();
    RECORDING.with(|r| {
        let mut r = r.borrow_mut();
        r.retain(|p| p.open());
        r.push(pass.clone());
    });
    pass
}

/// Marks `pass` finished: the buffers it held are free for every tensor.
pub(crate) fn finish(pass: &Pass) {
    pass.done.store(true, Ordering::Release);
    let _ = RECORDING.try_with(|r| r.borrow_mut().retain(|p| !Arc::ptr_eq(p, pass)));
}

/// Whether the only open pass of `users` is the one this thread is recording
/// now (the latest begun): its later commands run after its earlier ones.
fn recorded_here(users: &[Pass]) -> bool {
    RECORDING.with(|r| match r.borrow().last() {
        Some(current) => users.iter().filter(|u| u.open()).all(|u| Arc::ptr_eq(u, current)),
        None => false,
    })
}

/// Which buffers a new tensor may take.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(crate) enum Reuse {
    /// Also one held only by passes this thread is recording: the device
    /// writes the tensor, in commands recorded after the earlier uses.
    InPass,
    /// Only buffers no open pass uses: the host writes the tensor, and a host
    /// write lands before the next submit runs.
    Released,
}

#[derive(Default)]
struct Lists {
    free: HashMap<(Kind, u64), Vec<wgpu::Buffer>>,
    /// Buffers of dropped tensors that open passes still use, with those passes.
    held: Vec<((Kind, u64), wgpu::Buffer, Vec<Pass>)>,
}

impl Lists {
    /// Moves the held buffers whose passes have all finished to the free lists.
    fn release_finished(&mut self) {
        let mut i = 0;
        while i < self.held.len() {
            if self.held[i].2.iter().any(|p| p.open()) {
                i += 1;
            } else {
                let (key, buffer, _) = self.held.swap_remove(i);
                self.free.entry(key).or_default().push(buffer);
            }
        }
    }
}

pub(crate) struct Allocation {
    pub buffer: wgpu::Buffer,
    pub id: u64,
    kind: Kind,
    size: u64,
    lists: Weak<Mutex<Lists>>,
    /// The open passes that use the buffer.
    users: Mutex<Vec<Pass>>,
}

impl Allocation {
    /// Records that `pass` uses the buffer.
    pub(crate) fn used_by(&self, pass: &Pass) {
        let mut users = self.users.lock().unwrap();
        if !users.iter().any(|u| Arc::ptr_eq(u, pass)) {
            users.retain(|u| u.open());
            users.push(pass.clone());
        }
    }
}

impl Drop for Allocation {
    fn drop(&mut self) {
        if let Some(lists) = self.lists.upgrade() {
            let users: Vec<Pass> = std::mem::take(self.users.get_mut().unwrap()).into_iter().filter(|u| u.open()).collect();
            let key = (self.kind, self.size);
            let mut lists = lists.lock().unwrap();
            if users.is_empty() {
                lists.free.entry(key).or_default().push(self.buffer.clone());
            } else {
                lists.held.push((key, self.buffer.clone(), users));
            }
        }
    }
}

pub(crate) struct BufferPool {
    lists: Arc<Mutex<Lists>>,
    next_id: AtomicU64,
    counters: Arc<Counters>,
}

impl BufferPool {
    pub fn new(counters: Arc<Counters>) -> Self {
        BufferPool { lists: Arc::default(), next_id: AtomicU64::new(1), counters }
    }

    pub fn rounded(bytes: u64) -> u64 {
        bytes.max(4).div_ceil(ROUND) * ROUND
    }

    pub fn take(&self, device: &wgpu::Device, kind: Kind, bytes: u64, reuse: Reuse) -> Arc<Allocation> {
        let size = Self::rounded(bytes);
        let key = (kind, size);
        let (reused, users) = {
            let mut lists = self.lists.lock().unwrap();
            lists.release_finished();
            match lists.free.get_mut(&key).and_then(Vec::pop) {
                Some(b) => (Some(b), Vec::new()),
                None if reuse == Reuse::InPass => {
                    // The latest held one first, as the free lists go.
                    match lists.held.iter().rposition(|(k, _, users)| *k == key && recorded_here(users)) {
                        Some(i) => {
                            let (_, b, users) = lists.held.remove(i);
                            (Some(b), users)
                        }
                        None => (None, Vec::new()),
                    }
                }
                None => (None, Vec::new()),
            }
        };
        let buffer = reused.unwrap_or_else(|| {
            self.counters.buffers_created.fetch_add(1, Ordering::Relaxed);
            self.counters.bytes_allocated.fetch_add(size, Ordering::Relaxed);
            let usage = match kind {
                // UNIFORM too: kernels may read windows of a tensor through a
                // uniform binding (see `Binding::Uniform`).
                Kind::Storage => {
                    wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST
                }
                Kind::Staging => wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            };
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(match kind {
                    Kind::Storage => "tensor",
                    Kind::Staging => "staging",
                }),
                size,
                usage,
                mapped_at_creation: false,
            })
        });
        Arc::new(Allocation {
            buffer,
            id: self.next_id.fetch_add(1, Ordering::Relaxed),
            kind,
            size,
            lists: Arc::downgrade(&self.lists),
            // A buffer taken back within a pass stays held for it.
            users: Mutex::new(users),
        })
    }
}

#[cfg(test)]
mod tests {
    use crate::gpu::{DType, Gpu};
    use crate::ops::elementwise::{unary, Unary};
    use crate::ops::testutil::gpu;

    /// A tensor dropped between recording and submit: its buffer goes to no
    /// upload before the pass has run (the upload's data lands first and the
    /// pass would overwrite it), nor to another thread's tensor; the pass
    /// recording on the same thread takes it back, and after the submit
    /// everyone may.
    #[test]
    fn a_dropped_tensor_keeps_its_buffer_until_its_pass_has_run() {
        let Some(_) = gpu() else { return };
        // A device of its own: other tests' passes would share the pool.
        let g = Gpu::new(&crate::gpu::GpuOptions::from_env()).expect("second device on the test adapter");
        let n = 1000;
        let a: Vec<f32> = (0..n).map(|i| i as f32 - 300.0).collect();
        let ta = g.upload(&[n], &a).unwrap();
        let out = g.empty(&[n], DType::F32).unwrap();
        let mut rec = g.recorder();
        let tmp = g.empty(&[n], DType::F32).unwrap();
        unary(&mut rec, Unary::Relu, &ta, &tmp).unwrap();
        unary(&mut rec, Unary::Copy, &tmp, &out).unwrap();
        let held = tmp.buffer().clone();
        drop(tmp);
        let b: Vec<f32> = (0..n).map(|i| 0.5 * i as f32).collect();
        let tb = g.upload(&[n], &b).unwrap();
        assert!(tb.buffer() != &held, "an upload took a buffer the pass still uses");
        let elsewhere = std::thread::scope(|s| s.spawn(|| g.empty(&[n], DType::F32).unwrap()).join().unwrap());
        assert!(elsewhere.buffer() != &held, "another thread took a buffer the pass still uses");
        let here = g.empty(&[n], DType::F32).unwrap();
        assert!(here.buffer() == &held, "the pass takes its own dropped buffer back");
        drop(here);
        rec.submit().unwrap();
        assert_eq!(g.read(&tb).unwrap(), b, "the upload was not overwritten by the pass");
        let want: Vec<f32> = a.iter().map(|v| v.max(0.0)).collect();
        assert_eq!(g.read(&out).unwrap(), want);
        // Finished: the buffer is free for every thread again.
        let again = std::thread::scope(|s| s.spawn(|| g.empty(&[n], DType::F32).unwrap()).join().unwrap());
        assert!(again.buffer() == &held, "a finished pass's buffer is reused");
    }
}
