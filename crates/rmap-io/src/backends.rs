//! The private format backends behind [`crate::Reader`], and their dispatch.

use crate::reader::{Backend, Ctx, Input};
use crate::{Format, ReadOptions, Result};

pub(crate) fn open(
    format: Format,
    input: Input,
    ctx: Ctx,
    opts: &ReadOptions,
) -> Result<Box<dyn Backend>> {
    Ok(match format {
        Format::Xyz => Box::new(crate::text::XyzBackend::open(input, ctx)?),
        Format::Kitti => Box::new(crate::kitti::KittiBackend::open(input, ctx)?),
        other => return Err(crate::folder::unsupported(other, &ctx, opts)),
    })
}
