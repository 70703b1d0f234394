//! The raw shim declarations and the one safe handle over them.
//!
//! Unsafe code is denied workspace-wide; it is allowed here only, because calling the C++ shim
//! (shim/rmap_octomap_shim.cpp) is foreign code by nature. Every unsafe block below relies on
//! the same two facts: the handle is a live pointer returned by `rmap_octo_create` and freed
//! only in `Drop`, and every slice or out-pointer passed lives for the whole call.
#![allow(unsafe_code)]

use std::ffi::{CString, c_void};
use std::ptr::NonNull;

/// Opaque `octomap::OcTree`.
#[repr(C)]
pub(crate) struct RawOcTree {
    _private: [u8; 0],
}

#[repr(C)]
pub(crate) struct RawSensorModel {
    pub prob_hit: f64,
    pub prob_miss: f64,
    pub clamp_min: f64,
    pub clamp_max: f64,
    pub occupancy_threshold: f64,
}

type CellVisitor = extern "C" fn(*mut c_void, u16, u16, u16, f64, f64, f64, f32);

// Status codes of the shim.
pub(crate) const STATUS_OK: i32 = 0;
pub(crate) const STATUS_IO: i32 = 3;

unsafe extern "C" {
    fn rmap_octo_create(resolution: f64, model: *const RawSensorModel) -> *mut RawOcTree;
    fn rmap_octo_destroy(tree: *mut RawOcTree);
    fn rmap_octo_insert_point_cloud(
        tree: *mut RawOcTree,
        xyz: *const f64,
        n_points: usize,
        ox: f64,
        oy: f64,
        oz: f64,
        max_range: f64,
        lazy_eval: i32,
        discretize: i32,
    ) -> i32;
    fn rmap_octo_update_inner_occupancy(tree: *mut RawOcTree) -> i32;
    fn rmap_octo_prune(tree: *mut RawOcTree) -> i32;
    fn rmap_octo_count_cells(
        tree: *const RawOcTree,
        occupied: *mut u64,
        free_cells: *mut u64,
        leaf_nodes: *mut u64,
        all_nodes: *mut u64,
    ) -> i32;
    fn rmap_octo_for_each_cell(
        tree: *const RawOcTree,
        visit: CellVisitor,
        user: *mut c_void,
    ) -> i32;
    fn rmap_octo_search(
        tree: *const RawOcTree,
        x: f64,
        y: f64,
        z: f64,
        known: *mut i32,
        log_odds: *mut f32,
    ) -> i32;
    fn rmap_octo_cast_ray(
        tree: *const RawOcTree,
        ox: f64,
        oy: f64,
        oz: f64,
        dx: f64,
        dy: f64,
        dz: f64,
        ignore_unknown: i32,
        max_range: f64,
        hit: *mut i32,
        end_xyz: *mut f64,
    ) -> i32;
    fn rmap_octo_memory_usage(tree: *const RawOcTree) -> usize;
    fn rmap_octo_tree_depth(tree: *const RawOcTree) -> u32;
    fn rmap_octo_write_binary(tree: *const RawOcTree, path: *const std::ffi::c_char) -> i32;
    fn rmap_octo_write_full(tree: *const RawOcTree, path: *const std::ffi::c_char) -> i32;
    fn rmap_octo_write_binary_ml(tree: *mut RawOcTree, path: *const std::ffi::c_char) -> i32;
}

/// Owns one `OcTree`; the only place that touches the raw pointer.
pub(crate) struct Handle(NonNull<RawOcTree>);

// SAFETY: the OcTree is plain heap data with no thread affinity; moving the owning handle to
// another thread is fine. It is not `Sync`: OctoMap's const methods are not documented as safe
// to call concurrently.
unsafe impl Send for Handle {}

impl Drop for Handle {
    fn drop(&mut self) {
        // SAFETY: the pointer came from rmap_octo_create and is freed exactly once, here.
        unsafe { rmap_octo_destroy(self.0.as_ptr()) }
    }
}

/// One finest-level cell as the shim reports it.
pub(crate) struct RawCell {
    pub key: [u16; 3],
    pub center: [f64; 3],
    pub log_odds: f32,
}

extern "C" fn visit_trampoline<F: FnMut(RawCell)>(
    user: *mut c_void,
    kx: u16,
    ky: u16,
    kz: u16,
    cx: f64,
    cy: f64,
    cz: f64,
    log_odds: f32,
) {
    // SAFETY: `user` is the `&mut F` passed by `for_each_cell` below, alive during the call.
    let f = unsafe { &mut *user.cast::<F>() };
    f(RawCell { key: [kx, ky, kz], center: [cx, cy, cz], log_odds });
}

impl Handle {
    pub fn create(resolution: f64, model: &RawSensorModel) -> Option<Self> {
        // SAFETY: `model` is a valid reference for the call.
        NonNull::new(unsafe { rmap_octo_create(resolution, model) }).map(Handle)
    }

    /// `xyz` holds x,y,z triples. `max_range < 0` means unlimited.
    pub fn insert_point_cloud(
        &mut self,
        xyz: &[f64],
        origin: [f64; 3],
        max_range: f64,
        lazy_eval: bool,
        discretize: bool,
    ) -> i32 {
        // SAFETY: live handle; `xyz` holds `xyz.len() / 3` complete triples.
        unsafe {
            rmap_octo_insert_point_cloud(
                self.0.as_ptr(),
                xyz.as_ptr(),
                xyz.len() / 3,
                origin[0],
                origin[1],
                origin[2],
                max_range,
                i32::from(lazy_eval),
                i32::from(discretize),
            )
        }
    }

    pub fn update_inner_occupancy(&mut self) -> i32 {
        // SAFETY: live handle.
        unsafe { rmap_octo_update_inner_occupancy(self.0.as_ptr()) }
    }

    pub fn prune(&mut self) -> i32 {
        // SAFETY: live handle.
        unsafe { rmap_octo_prune(self.0.as_ptr()) }
    }

    /// (status, occupied, free, leaf nodes, all nodes), counted in finest-level cells.
    pub fn count_cells(&self) -> (i32, [u64; 4]) {
        let mut out = [0u64; 4];
        let [occ, free, leaves, nodes] = &mut out;
        // SAFETY: live handle; four distinct valid out-pointers.
        let status = unsafe { rmap_octo_count_cells(self.0.as_ptr(), occ, free, leaves, nodes) };
        (status, out)
    }

    pub fn for_each_cell<F: FnMut(RawCell)>(&self, mut f: F) -> i32 {
        let user: *mut F = &mut f;
        // SAFETY: live handle; the trampoline is instantiated for exactly this `F`, and `f`
        // outlives the call (the shim keeps no reference after returning).
        unsafe {
            rmap_octo_for_each_cell(self.0.as_ptr(), visit_trampoline::<F>, user.cast::<c_void>())
        }
    }

    /// (status, log-odds if the cell is known).
    pub fn search(&self, p: [f64; 3]) -> (i32, Option<f32>) {
        let mut known = 0i32;
        let mut log_odds = 0f32;
        // SAFETY: live handle; valid out-pointers.
        let status = unsafe {
            rmap_octo_search(self.0.as_ptr(), p[0], p[1], p[2], &mut known, &mut log_odds)
        };
        (status, (known != 0).then_some(log_odds))
    }

    /// (status, hit, end cell centre). `max_range <= 0` means unlimited.
    pub fn cast_ray(
        &self,
        origin: [f64; 3],
        direction: [f64; 3],
        ignore_unknown: bool,
        max_range: f64,
    ) -> (i32, bool, [f64; 3]) {
        let mut hit = 0i32;
        let mut end = [0f64; 3];
        // SAFETY: live handle; `end` has room for the three coordinates written.
        let status = unsafe {
            rmap_octo_cast_ray(
                self.0.as_ptr(),
                origin[0],
                origin[1],
                origin[2],
                direction[0],
                direction[1],
                direction[2],
                i32::from(ignore_unknown),
                max_range,
                &mut hit,
                end.as_mut_ptr(),
            )
        };
        (status, hit != 0, end)
    }

    pub fn memory_usage(&self) -> usize {
        // SAFETY: live handle.
        unsafe { rmap_octo_memory_usage(self.0.as_ptr()) }
    }

    pub fn tree_depth(&self) -> u32 {
        // SAFETY: live handle.
        unsafe { rmap_octo_tree_depth(self.0.as_ptr()) }
    }

    pub fn write_binary(&self, path: &CString) -> i32 {
        // SAFETY: live handle; `path` is NUL-terminated and outlives the call.
        unsafe { rmap_octo_write_binary(self.0.as_ptr(), path.as_ptr()) }
    }

    pub fn write_full(&self, path: &CString) -> i32 {
        // SAFETY: live handle; `path` is NUL-terminated and outlives the call.
        unsafe { rmap_octo_write_full(self.0.as_ptr(), path.as_ptr()) }
    }

    pub fn write_binary_ml(&mut self, path: &CString) -> i32 {
        // SAFETY: live handle, borrowed mutably (writeBinary changes the tree); `path` is
        // NUL-terminated and outlives the call.
        unsafe { rmap_octo_write_binary_ml(self.0.as_ptr(), path.as_ptr()) }
    }
}
