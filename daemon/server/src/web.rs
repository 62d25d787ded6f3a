//! The browser editor's files, embedded at build time (see `build.rs`), served beside gRPC and
//! gRPC-web on the daemon's one address: `GET /` is the page, the rest are its assets. The page
//! is public; every call it makes carries the token like any other client's.

use axum::body::Body;
use axum::http::{header, Method, Request, Response, StatusCode};

include!(concat!(env!("OUT_DIR"), "/web_assets.rs"));

/// Answers a request that no gRPC service took: a file of the page, or 404.
pub async fn serve(request: Request<Body>) -> Response<Body> {
    let not_found = || {
        Response::builder()
            .status(StatusCode::NOT_FOUND)
            .header(header::CONTENT_TYPE, "text/plain; charset=utf-8")
            .body(Body::from(
                "not found: cadmeshd serves its editor at / and gRPC elsewhere\n",
            ))
            .unwrap_or_default()
    };
    if request.method() != Method::GET && request.method() != Method::HEAD {
        return not_found();
    }
    let path = match request.uri().path() {
        "/" | "" => "/index.html",
        p => p,
    };
    let Some((_, content_type, bytes)) = ASSETS.iter().find(|(url, _, _)| *url == path) else {
        return not_found();
    };
    Response::builder()
        .status(StatusCode::OK)
        .header(header::CONTENT_TYPE, *content_type)
        // The daemon and its page are upgraded together: never keep an old page.
        .header(header::CACHE_CONTROL, "no-cache")
        .body(if request.method() == Method::HEAD {
            Body::empty()
        } else {
            Body::from(*bytes)
        })
        .unwrap_or_else(|_| not_found())
}
