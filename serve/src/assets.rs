//! The explorer's page, script and style sheet, embedded in the binary (hand-written, no
//! framework, nothing fetched from elsewhere).

/// The one HTML document every page path serves.
pub const INDEX_HTML: &str = include_str!("assets/index.html");
/// The script that reads the API and draws each page (tables, the peak map, SVG trends).
pub const APP_JS: &str = include_str!("assets/app.js");
/// The style sheet.
pub const APP_CSS: &str = include_str!("assets/app.css");
