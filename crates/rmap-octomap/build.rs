//! Builds rmap's C++ shim over the system OctoMap (liboctomap + liboctomath).
//!
//! Looks for the headers and libraries in `OCTOMAP_INCLUDE_DIR` / `OCTOMAP_LIB_DIR` when set,
//! otherwise in the usual system prefixes, and stops with an install hint when they are missing.

use std::env;
use std::path::{Path, PathBuf};

const INSTALL_HINT: &str = "OctoMap was not found. Install it with `apt-get install liboctomap-dev` \
     (Debian/Ubuntu), or point OCTOMAP_INCLUDE_DIR (the folder holding octomap/OcTree.h) and \
     OCTOMAP_LIB_DIR (the folder holding liboctomap and liboctomath) at your own build.";

fn main() {
    println!("cargo:rerun-if-changed=shim/rmap_octomap_shim.cpp");
    println!("cargo:rerun-if-env-changed=OCTOMAP_INCLUDE_DIR");
    println!("cargo:rerun-if-env-changed=OCTOMAP_LIB_DIR");

    let include_dir =
        find_dir("OCTOMAP_INCLUDE_DIR", &["/usr/include", "/usr/local/include"], |dir| {
            dir.join("octomap/OcTree.h").is_file()
        })
        .unwrap_or_else(|| fail("headers (octomap/OcTree.h) missing"));

    let multiarch =
        format!("/usr/lib/{}-linux-gnu", env::var("CARGO_CFG_TARGET_ARCH").unwrap_or_default());
    let lib_dir = find_dir(
        "OCTOMAP_LIB_DIR",
        &[&multiarch, "/usr/lib", "/usr/lib64", "/usr/local/lib"],
        |dir| has_lib(dir, "octomap") && has_lib(dir, "octomath"),
    )
    .unwrap_or_else(|| fail("libraries (liboctomap, liboctomath) missing"));

    cc::Build::new()
        .cpp(true)
        .std("c++14")
        .file("shim/rmap_octomap_shim.cpp")
        .include(&include_dir)
        .warnings(false)
        .compile("rmap_octomap_shim");

    println!("cargo:rustc-link-search=native={}", lib_dir.display());
    println!("cargo:rustc-link-lib=octomap");
    println!("cargo:rustc-link-lib=octomath");
}

fn find_dir(var: &str, defaults: &[&str], ok: impl Fn(&Path) -> bool) -> Option<PathBuf> {
    if let Some(dir) = env::var_os(var) {
        let dir = PathBuf::from(dir);
        return ok(&dir).then_some(dir);
    }
    defaults.iter().map(PathBuf::from).find(|dir| ok(dir))
}

fn has_lib(dir: &Path, name: &str) -> bool {
    ["so", "a", "dylib"].iter().any(|ext| dir.join(format!("lib{name}.{ext}")).is_file())
}

fn fail(what: &str) -> ! {
    panic!("rmap-octomap: OctoMap {what}. {INSTALL_HINT}");
}
