//! A two-scan folder written to a temp dir, read through `Reader::from_path`: the uos
//! layout (`scanNNN.3d` + `.pose` or `.frames`) or riegl_txt (`scanNNN.txt` + `.dat`).
//!
//! Input: byte 0 the read options (rmap_fuzz::options), byte 1 the layout (bit 0 riegl,
//! bit 1 `.frames` instead of `.pose`), byte 2 the pose file's length L; then L bytes of
//! pose and the rest the scan file. Scan 1 is a copy of scan 0, so multi-scan code runs.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let [flags, layout, pose_len, rest @ ..] = data else { return };
    let (pose, scan) = rest.split_at(usize::from(*pose_len).min(rest.len()));
    let (data_ext, pose_ext) = match (layout & 1, layout & 2) {
        (1, _) => ("txt", "dat"),
        (_, 0) => ("3d", "pose"),
        _ => ("3d", "frames"),
    };
    let dir = tempfile::tempdir().expect("tempdir");
    for n in ["000", "001"] {
        std::fs::write(dir.path().join(format!("scan{n}.{data_ext}")), scan).expect("write");
        std::fs::write(dir.path().join(format!("scan{n}.{pose_ext}")), pose).expect("write");
    }
    rmap_fuzz::read_path(dir.path(), &rmap_fuzz::options(*flags));
});
