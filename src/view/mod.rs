//! The interactive view (`wavetank view`): a winit window with a wgpu surface, the
//! simulation drawn on the GPU ([`render`]) and an egui side panel ([`app`]).
//!
//! [`render`] works without a window (it draws into any texture), which is how it is
//! tested (`tests/view_render.rs`).

pub mod app;
pub mod render;

pub use render::{Layers, Source, ViewRenderer, ViewStyle};
