//! The viewer's images: crops of frame JPEGs around a product's evidence box, and the store's
//! occupancy map as a PNG the page lays under its SVG overlay.

use std::collections::HashMap;
use std::io::Cursor;
use std::sync::Arc;

use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::http::header::{CACHE_CONTROL, CONTENT_TYPE};
use axum::response::{IntoResponse, Response};
use image::{GrayImage, ImageFormat, Luma};
use shared::map::{Cell, OccupancyGrid};

use super::results;
use crate::api::error::ApiError;
use crate::api::frames::{frame_jpeg, parse_id};
use crate::api::AppState;

/// JPEG quality of crops: small enough for a product list, sharp enough to read a label.
const CROP_QUALITY: u8 = 85;
/// Coordinates beyond this are certainly not pixels of a camera frame.
const MAX_COORD: f64 = 1.0e6;

/// A crop rectangle in whole pixels, inside the image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CropRect {
    pub x: u32,
    pub y: u32,
    pub w: u32,
    pub h: u32,
}

fn param(q: &HashMap<String, String>, key: &str) -> Result<f64, ApiError> {
    let raw = q
        .get(key)
        .ok_or_else(|| ApiError::bad_request(format!("query parameter {key} is missing")))?;
    match raw.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v.abs() <= MAX_COORD => Ok(v),
        _ => Err(ApiError::bad_request(format!(
            "query parameter {key}={raw:?} is not a pixel coordinate"
        ))),
    }
}

/// The requested rectangle (left, top, width, height; fractional pixels widen it outwards),
/// clamped to a `width`×`height` image; an error when nothing of it is left.
pub fn crop_rect(
    q: &HashMap<String, String>,
    width: u32,
    height: u32,
) -> Result<CropRect, ApiError> {
    let (x, y, w, h) = (
        param(q, "x")?,
        param(q, "y")?,
        param(q, "w")?,
        param(q, "h")?,
    );
    if w <= 0.0 || h <= 0.0 {
        return Err(ApiError::bad_request("w and h must be positive"));
    }
    let x0 = x.floor().max(0.0);
    let y0 = y.floor().max(0.0);
    let x1 = (x + w).ceil().min(f64::from(width));
    let y1 = (y + h).ceil().min(f64::from(height));
    if x1 <= x0 || y1 <= y0 {
        return Err(ApiError::bad_request(format!(
            "the crop lies outside the {width}x{height} frame"
        )));
    }
    // In range by the clamps above.
    Ok(CropRect {
        x: x0 as u32,
        y: y0 as u32,
        w: (x1 - x0) as u32,
        h: (y1 - y0) as u32,
    })
}

fn crop_jpeg(bytes: &[u8], q: &HashMap<String, String>, frame: i64) -> Result<Vec<u8>, ApiError> {
    let img = image::load_from_memory_with_format(bytes, ImageFormat::Jpeg).map_err(|e| {
        tracing::error!("frame {frame}: {e}");
        ApiError::internal(format!("frame {frame}: undecodable JPEG: {e}"))
    })?;
    let r = crop_rect(q, img.width(), img.height())?;
    let part = img.crop_imm(r.x, r.y, r.w, r.h).to_rgb8();
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, CROP_QUALITY)
        .encode_image(&part)
        .map_err(|e| ApiError::internal(format!("frame {frame}: encoding the crop: {e}")))?;
    Ok(out)
}

/// `GET /api/v1/frames/{id}/crop?x=&y=&w=&h=`: part of a frame's JPEG, as a JPEG.
#[utoipa::path(get, path = "/api/v1/frames/{id}/crop", tag = "results",
    params(("id" = i64, Path, description = "Frame id"),
           ("x" = f64, Query, description = "Left edge, pixels"),
           ("y" = f64, Query, description = "Top edge, pixels"),
           ("w" = f64, Query, description = "Width, pixels (positive)"),
           ("h" = f64, Query, description = "Height, pixels (positive)")),
    responses(
        (status = 200, description = "The crop, clamped to the frame", content_type = "image/jpeg"),
        (status = 400, description = "Missing or bad x, y, w, h, or a crop outside the frame", body = shared::upload::ErrorBody),
        (status = 404, description = "No such frame", body = shared::upload::ErrorBody),
    ))]
pub async fn crop(
    State(s): State<Arc<AppState>>,
    Path(raw): Path<String>,
    query: Result<Query<HashMap<String, String>>, QueryRejection>,
) -> Result<Response, ApiError> {
    let id = parse_id(&raw, "frame")?;
    let Query(q) = query.map_err(|e| ApiError::bad_request(e.body_text()))?;
    let bytes = frame_jpeg(&s, id).await?;
    let jpeg = tokio::task::spawn_blocking(move || crop_jpeg(&bytes, &q, id))
        .await
        .map_err(|e| ApiError::internal(format!("crop task: {e}")))??;
    Ok((
        [
            (CONTENT_TYPE, "image/jpeg"),
            (CACHE_CONTROL, "max-age=3600"),
        ],
        jpeg,
    )
        .into_response())
}

/// The grid as map_saver's shades, top row the map's far edge (y up in the map, down in images).
pub fn grid_image(grid: &OccupancyGrid) -> GrayImage {
    let (w, h) = (grid.width() as u32, grid.height() as u32);
    GrayImage::from_fn(w, h, |px, py| {
        let cy = i64::from(h - 1 - py);
        Luma([match grid.get(i64::from(px), cy) {
            Cell::Free => 254,
            Cell::Occupied => 60,
            Cell::Unknown => 205,
        }])
    })
}

/// `GET /api/v1/runs/{id}/store_map.png`: the occupancy map of the run's store, one pixel per
/// cell.
#[utoipa::path(get, path = "/api/v1/runs/{id}/store_map.png", tag = "results",
    params(("id" = i64, Path, description = "Run id")),
    responses(
        (status = 200, description = "The store's occupancy map", content_type = "image/png"),
        (status = 404, description = "No such run, or its store has no profile", body = shared::upload::ErrorBody),
    ))]
pub async fn store_map_png(
    State(s): State<Arc<AppState>>,
    Path(raw): Path<String>,
) -> Result<Response, ApiError> {
    let id = parse_id(&raw, "run")?;
    let run =
        s.db.call(move |c| results::run_row(c, id))
            .await?
            .ok_or_else(|| ApiError::not_found("run"))?;
    let data_dir = s.data_dir.clone();
    let png = tokio::task::spawn_blocking(move || -> Result<Vec<u8>, ApiError> {
        let map = results::load_semantic(&data_dir, &run)?
            .ok_or_else(|| ApiError::not_found("semantic map of this run"))?;
        let ros = results::store_map(&data_dir, &map.store)
            .ok_or_else(|| ApiError::not_found("map of this run's store"))?;
        let mut out = Vec::new();
        grid_image(&ros.grid)
            .write_to(&mut Cursor::new(&mut out), ImageFormat::Png)
            .map_err(|e| ApiError::internal(format!("encoding the map: {e}")))?;
        Ok(out)
    })
    .await
    .map_err(|e| ApiError::internal(format!("map task: {e}")))??;
    Ok(([(CONTENT_TYPE, "image/png")], png).into_response())
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::StatusCode;

    fn q(pairs: &[(&str, &str)]) -> HashMap<String, String> {
        pairs
            .iter()
            .map(|(k, v)| ((*k).to_string(), (*v).to_string()))
            .collect()
    }

    #[test]
    fn crops_are_clamped_to_the_image() {
        let r = crop_rect(
            &q(&[("x", "10.5"), ("y", "-4"), ("w", "20"), ("h", "8")]),
            100,
            50,
        )
        .unwrap();
        assert_eq!(
            r,
            CropRect {
                x: 10,
                y: 0,
                w: 21,
                h: 4
            }
        );
        let r = crop_rect(
            &q(&[("x", "90"), ("y", "40"), ("w", "50"), ("h", "50")]),
            100,
            50,
        )
        .unwrap();
        assert_eq!(
            r,
            CropRect {
                x: 90,
                y: 40,
                w: 10,
                h: 10
            }
        );
    }

    #[test]
    fn bad_crops_are_bad_requests() {
        for bad in [
            q(&[("x", "1"), ("y", "1"), ("w", "5")]),
            q(&[("x", "a"), ("y", "1"), ("w", "5"), ("h", "5")]),
            q(&[("x", "NaN"), ("y", "1"), ("w", "5"), ("h", "5")]),
            q(&[("x", "1"), ("y", "1"), ("w", "0"), ("h", "5")]),
            q(&[("x", "1"), ("y", "1"), ("w", "5"), ("h", "-5")]),
            q(&[("x", "200"), ("y", "1"), ("w", "5"), ("h", "5")]),
            q(&[("x", "1e300"), ("y", "1"), ("w", "5"), ("h", "5")]),
        ] {
            let e = crop_rect(&bad, 100, 50).unwrap_err();
            assert_eq!(e.status, StatusCode::BAD_REQUEST, "{bad:?}");
        }
    }

    #[test]
    fn the_map_image_puts_the_far_edge_on_top() {
        let mut g = OccupancyGrid::new(
            3,
            2,
            0.05,
            shared::geometry::Pose2 {
                x: 0.0,
                y: 0.0,
                theta: 0.0,
            },
            Cell::Free,
        );
        g.set(0, 1, Cell::Occupied);
        let img = grid_image(&g);
        assert_eq!(img.dimensions(), (3, 2));
        assert_eq!(img.get_pixel(0, 0).0[0], 60);
        assert_eq!(img.get_pixel(0, 1).0[0], 254);
    }
}
