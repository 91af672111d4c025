//! The one-shot commands, one file each.

pub(crate) mod check;
pub(crate) mod convert;
pub(crate) mod demo;
pub(crate) mod evaluate;
pub(crate) mod export_stl;
pub(crate) mod list;
pub(crate) mod metrics;
pub(crate) mod optimize;
pub(crate) mod plan;
pub(crate) mod send;
pub(crate) mod virtual_printer;
