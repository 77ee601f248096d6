//! The dashboard at `/`: one page, embedded in the binary, that polls this node's own JSON
//! routes (`/status`, `/summaries`, `/rounds`, `/peers`) and draws plain SVG. No script
//! or font from anywhere else, so it works on a node without internet, and no build step.

use axum::http::header::{CACHE_CONTROL, CONTENT_TYPE};
use axum::response::IntoResponse;

/// The page (HTML, CSS and script in one file).
const PAGE: &str = include_str!("dashboard.html");

/// `GET /`.
pub(super) async fn page() -> impl IntoResponse {
    (
        [
            (CONTENT_TYPE, "text/html; charset=utf-8"),
            (CACHE_CONTROL, "no-cache"),
        ],
        PAGE,
    )
}
