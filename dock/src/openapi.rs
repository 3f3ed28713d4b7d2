//! The OpenAPI description, generated from the handlers' annotations.

use axum::Json;
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::{Modify, OpenApi};

use crate::api::{frames, reports, results, views};
use crate::upload::routes;
use crate::web::{self, images};

struct BearerAuth;

impl Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
        );
    }
}

/// The dock's API.
#[derive(OpenApi)]
#[openapi(
    info(title = "dock", description = "Run-log uploads and the dock's job queue."),
    paths(
        routes::create, routes::status, routes::offset, routes::append,
        views::robots, views::runs, views::run, views::run_segments, views::segments, views::jobs, views::job,
        frames::run_frames, frames::frame_image, reports::create, reports::list,
        results::semantic, results::sections_csv, results::semantic_map_png,
        images::store_map_png, images::crop, web::changes_json, web::changes_csv_route,
    ),
    modifiers(&BearerAuth),
    tags((name = "uploads", description = "Resumable segment upload (docs/upload-protocol.md)"),
         (name = "views", description = "Read-only views"),
         (name = "reports", description = "Robots' reports about their day (docs/boot.md)"),
         (name = "results", description = "A processed run's semantic map and exports"))
)]
pub struct ApiDoc;

/// `GET /api/v1/openapi.json`.
pub async fn serve() -> Json<utoipa::openapi::OpenApi> {
    Json(ApiDoc::openapi())
}
