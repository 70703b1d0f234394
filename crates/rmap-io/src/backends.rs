//! The private format backends behind [`crate::Reader`], and their dispatch.

use crate::reader::{Backend, Ctx, Input};
use crate::{Format, ReadOptions, Result};

pub(crate) fn open(
    format: Format,
    input: Input,
    ctx: Ctx,
    opts: &ReadOptions,
) -> Result<Box<dyn Backend>> {
    if let Input::Path(dir) = &input
        && dir.is_dir()
        && matches!(format, Format::Pcd | Format::Ply | Format::Kitti | Format::Xyz)
    {
        return Ok(Box::new(crate::files::FilesBackend::open(&dir.clone(), format, ctx, opts)?));
    }
    Ok(match format {
        Format::Xyz => Box::new(crate::text::XyzBackend::open(input, ctx)?),
        Format::Kitti => Box::new(crate::kitti::KittiBackend::open(input, ctx, opts)?),
        Format::Ply => Box::new(crate::ply::PlyBackend::open(input, ctx)?),
        Format::Pcd => Box::new(crate::pcd::PcdBackend::open(input, ctx)?),
        Format::Las => Box::new(crate::las::LasBackend::open(input, ctx, opts)?),
        Format::Uos => Box::new(crate::uos::open_uos(input, ctx, opts)?),
        Format::RieglTxt => Box::new(crate::riegl::open_riegl(input, ctx, opts)?),
        Format::Graph => Box::new(crate::graph::GraphBackend::open(input, ctx, opts)?),
        Format::GraphLog => Box::new(crate::graph::GraphLogBackend::open(input, ctx, opts)?),
    })
}
