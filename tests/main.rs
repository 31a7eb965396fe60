//! End-to-end tests: each runs the real `dfr` binary on real files in a temporary workspace.

mod util;

mod bad_input;
mod bounds;
mod c_plugin;
mod demo;
mod features;
mod feedback;
mod import;
mod import_once;
mod integrity;
mod isolation;
mod linear;
mod mine;
mod miners;
mod minirocket;
mod model;
mod outputs;
mod plugin_host;
mod plugins_new;
mod predict;
mod reliability;
mod run;
mod runs;
mod serve;
mod simulate;
mod study_protocols;
mod trust;
mod watch;
