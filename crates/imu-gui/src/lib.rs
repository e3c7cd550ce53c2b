#![doc = include_str!("../README.md")]

pub mod app;
pub mod backend;
pub mod cli;
pub mod headless;
pub mod run;
pub mod sources;
pub mod store;
pub mod testdata;
pub mod view3d;

pub use app::GuiApp;
pub use backend::{Backend, Command, ConnectRequest, Event, Feed, FeedError, SourceSpec, Speed};
pub use store::{Ring, Store};
