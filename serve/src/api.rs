//! The explorer's routes: the JSON API under `/api/` and the pages. Every answer of the API is
//! what a `dfr_app` call returns, as the CLI's `--json` prints it; a request the call refuses
//! (a class the run does not have, a pair written wrong) is a 400 with the same message, and a
//! failure of the workspace itself (a damaged file) a 500 with its message.

use std::sync::Arc;

use axum::extract::{Path as UrlPath, Query, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use dfr_app::AppError;
use dfr_app::trends::{Level, TrendRows, parse_query_pair};
use dfr_store::{StoreError, TrendQuery};
use serde_json::{Value, json};

use crate::{Explorer, assets};

/// What every request reads (opened once; requests only read it).
type Shared = Arc<Explorer>;

/// The explorer's router over an open workspace and its reports.
pub fn router(ws: Shared) -> Router {
    Router::new()
        .route("/api/datasets", get(datasets))
        .route("/api/datasets/{name}", get(dataset))
        .route("/api/runs", get(runs))
        .route("/api/runs/{id}", get(run))
        .route("/api/runs/{id}/trends", get(trends))
        .route("/api/runs/{id}/peaks", get(peaks))
        .route("/api/runs/{id}/curves", get(curves))
        .route("/api/runs/{id}/objects/{object}", get(object))
        .route("/api/reports", get(reports))
        .route("/api/reports/{name}", get(report))
        .route("/api/reports/{name}/figures/{figure}", get(figure))
        .route("/api/{*rest}", get(no_endpoint))
        .route("/assets/app.js", get(|| async { asset(assets::APP_JS, "text/javascript") }))
        .route("/assets/app.css", get(|| async { asset(assets::APP_CSS, "text/css") }))
        .route("/", get(page))
        .route("/runs/{id}", get(page))
        .route("/runs/{id}/trend", get(page))
        .route("/runs/{id}/compare", get(page))
        .route("/reports/{name}", get(page))
        .fallback(no_page)
        .layer(axum::middleware::map_response(secure))
        .with_state(ws)
}

/// A refused request or a failed call: its status and message, sent as `{"error": message}`.
#[derive(Debug)]
struct ApiError {
    status: StatusCode,
    message: String,
}

impl ApiError {
    fn bad(message: impl Into<String>) -> ApiError {
        ApiError { status: StatusCode::BAD_REQUEST, message: message.into() }
    }
}

impl From<AppError> for ApiError {
    fn from(e: AppError) -> Self {
        ApiError { status: status_of(&e), message: e.to_string() }
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        AppError::from(e).into()
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        (self.status, Json(json!({ "error": self.message }))).into_response()
    }
}

/// 400 for what the request asked (a run, class, pair, t, dataset or report that is not
/// there, a parameter written wrong), 500 for what went wrong in the workspace.
fn status_of(e: &AppError) -> StatusCode {
    match e {
        AppError::Invalid(_) | AppError::OutputPath(_) => StatusCode::BAD_REQUEST,
        AppError::Store(s) => match **s {
            StoreError::Query { .. }
            | StoreError::Run { .. }
            | StoreError::UnknownDataset { .. }
            | StoreError::BadName { .. } => StatusCode::BAD_REQUEST,
            _ => StatusCode::INTERNAL_SERVER_ERROR,
        },
        AppError::Context { source, .. } => status_of(source),
        _ => StatusCode::INTERNAL_SERVER_ERROR,
    }
}

type Answer = Result<Json<Value>, ApiError>;

/// A request's query parameters, each allowed once and only those an endpoint takes.
struct Params(Vec<(String, String)>);

impl Params {
    fn checked(
        Query(list): Query<Vec<(String, String)>>,
        allowed: &[&str],
    ) -> Result<Params, ApiError> {
        for (i, (key, _)) in list.iter().enumerate() {
            if !allowed.contains(&key.as_str()) {
                let known = if allowed.is_empty() { "none".into() } else { allowed.join(", ") };
                return Err(ApiError::bad(format!(
                    "unknown parameter '{key}' (parameters: {known})"
                )));
            }
            if list[..i].iter().any(|(k, _)| k == key) {
                return Err(ApiError::bad(format!("parameter '{key}' given twice")));
            }
        }
        Ok(Params(list))
    }

    /// The parameter's value; an empty one (`?class=&top=5`, as a form sends it) is not given.
    fn text(&self, key: &str) -> Option<&str> {
        self.0.iter().find(|(k, v)| k == key && !v.is_empty()).map(|(_, v)| v.as_str())
    }

    fn number<T: std::str::FromStr>(&self, key: &str, what: &str) -> Result<Option<T>, ApiError> {
        self.text(key)
            .map(|v| v.parse().map_err(|_| ApiError::bad(format!("{key} '{v}': not {what}"))))
            .transpose()
    }

    fn pair(&self) -> Result<Option<(String, String)>, ApiError> {
        Ok(self.text("pair").map(parse_query_pair).transpose()?)
    }
}

fn run_id(text: &str) -> Result<i64, ApiError> {
    text.parse().map_err(|_| ApiError::bad(format!("run id '{text}' is not a number")))
}

fn to_json(value: impl serde::Serialize) -> Answer {
    serde_json::to_value(value).map(Json).map_err(|e| AppError::from(e).into())
}

/// `/api/datasets`: what `dfr datasets --json` prints.
async fn datasets(State(ws): State<Shared>, q: Query<Vec<(String, String)>>) -> Answer {
    Params::checked(q, &[])?;
    to_json(dfr_app::datasets::list(ws.ws.root()).await?)
}

/// `/api/datasets/{name}`: what `dfr show NAME --json` prints.
async fn dataset(State(ws): State<Shared>, UrlPath(name): UrlPath<String>) -> Answer {
    let detail = dfr_app::datasets::show(ws.ws.root(), &name).await?;
    Ok(Json(dfr_app::datasets::detail_json(&detail)?))
}

/// `/api/runs`: what `dfr runs --json` prints.
async fn runs(State(ws): State<Shared>, q: Query<Vec<(String, String)>>) -> Answer {
    Params::checked(q, &[])?;
    to_json(dfr_app::runs::list(ws.ws.root()).await?)
}

/// `/api/runs/{id}`: the run's entry of `dfr runs --json`.
async fn run(State(ws): State<Shared>, UrlPath(id): UrlPath<String>) -> Answer {
    let id = run_id(&id)?;
    let listed = dfr_app::runs::list(ws.ws.root()).await?;
    match listed.into_iter().find(|r| r.id == id) {
        Some(r) => to_json(r),
        None => Err(ApiError::bad(format!("no run {id}"))),
    }
}

/// `/api/runs/{id}/trends?class=&peak_at=&pair=A,B&top=&min_support=&level=class|object`:
/// what `dfr trends ID … --json` prints.
async fn trends(
    State(ws): State<Shared>,
    UrlPath(id): UrlPath<String>,
    q: Query<Vec<(String, String)>>,
) -> Answer {
    let id = run_id(&id)?;
    let p = Params::checked(q, &["class", "peak_at", "pair", "top", "min_support", "level"])?;
    let query = TrendQuery {
        peak_at: p.number("peak_at", "an integer")?,
        pair: p.pair()?,
        class: p.text("class").map(str::to_string),
        min_support: p.number("min_support", "a number")?,
        top: p.number("top", "a count")?,
    };
    let level = match p.text("level") {
        None | Some("class") => Level::Class,
        Some("object") => Level::Object,
        Some(other) => return Err(ApiError::bad(format!("level '{other}': class or object"))),
    };
    Ok(Json(match dfr_app::trends::trends(&ws.ws, id, &query, level).await? {
        TrendRows::Class(rows) => serde_json::to_value(rows).map_err(AppError::from)?,
        TrendRows::Object(found) => Value::Array(found.rows().map(|r| json!(r)).collect()),
    }))
}

/// `/api/runs/{id}/peaks`: the run's peak map.
async fn peaks(
    State(ws): State<Shared>,
    UrlPath(id): UrlPath<String>,
    q: Query<Vec<(String, String)>>,
) -> Answer {
    let id = run_id(&id)?;
    Params::checked(q, &[])?;
    to_json(dfr_app::explore::peak_map(&ws.ws, id).await?)
}

/// The most object trends `/api/runs/{id}/curves` returns per class, unless `limit` says.
const CURVES_PER_CLASS: usize = 200;

/// `/api/runs/{id}/curves?pair=A,B[&class=C][&limit=N]`: one pair's object trends per class.
async fn curves(
    State(ws): State<Shared>,
    UrlPath(id): UrlPath<String>,
    q: Query<Vec<(String, String)>>,
) -> Answer {
    let id = run_id(&id)?;
    let p = Params::checked(q, &["pair", "class", "limit"])?;
    let Some(pair) = p.pair()? else {
        return Err(ApiError::bad("give pair=A,B"));
    };
    let limit = p.number("limit", "a count")?.unwrap_or(CURVES_PER_CLASS);
    let class = p.text("class").map(str::to_string);
    to_json(dfr_app::explore::pair_curves(&ws.ws, id, pair, class, limit).await?)
}

/// `/api/runs/{id}/objects/{object}[?pair=A,B]`: an object's raw readings and its trends.
async fn object(
    State(ws): State<Shared>,
    UrlPath((id, object)): UrlPath<(String, String)>,
    q: Query<Vec<(String, String)>>,
) -> Answer {
    let id = run_id(&id)?;
    let p = Params::checked(q, &["pair"])?;
    to_json(dfr_app::explore::object_view(&ws.ws, id, &object, p.pair()?).await?)
}

/// `/api/reports`: the study reports the workspace holds.
async fn reports(State(ws): State<Shared>) -> Answer {
    to_json(&ws.reports)
}

/// `/api/reports/{name}`: a report's results and Markdown.
async fn report(State(ws): State<Shared>, UrlPath(name): UrlPath<String>) -> Answer {
    to_json(dfr_app::explore::report(&ws.reports, &name)?)
}

/// `/api/reports/{name}/figures/{figure}`: one of a report's SVG figures.
async fn figure(
    State(ws): State<Shared>,
    UrlPath((name, figure)): UrlPath<(String, String)>,
) -> Result<Response, ApiError> {
    let svg = dfr_app::explore::report_figure(&ws.reports, &name, &figure)?;
    Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg).into_response())
}

async fn no_endpoint(UrlPath(rest): UrlPath<String>) -> ApiError {
    ApiError { status: StatusCode::NOT_FOUND, message: format!("no endpoint /api/{rest}") }
}

/// Every page is the one embedded document; its script draws the page the path names.
async fn page() -> Html<&'static str> {
    Html(assets::INDEX_HTML)
}

async fn no_page() -> (StatusCode, Html<&'static str>) {
    (StatusCode::NOT_FOUND, Html(assets::INDEX_HTML))
}

fn asset(body: &'static str, kind: &'static str) -> Response {
    ([(header::CONTENT_TYPE, kind)], body).into_response()
}

/// Every answer may load only the explorer's own scripts, styles and images, and is never
/// sniffed as another type.
async fn secure(mut response: Response) -> Response {
    let headers = response.headers_mut();
    headers.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(
            "default-src 'self'; img-src 'self' data:; frame-ancestors 'none'",
        ),
    );
    headers.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    response
}
