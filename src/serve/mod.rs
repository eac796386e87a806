//! `asmkb serve`: the workspace over HTTP/JSON, the repair brain of an executor that
//! runs the trees on a robot (BehaviorTree.CPP). The contract is docs/SERVICE.md.
//!
//! Each posted mission is a *cell* with its own pipeline, tree revisions and
//! contingency state (attempts per repair, carried across failure reports so the ladder
//! climbs). Requests on one cell are serialized by the cell's lock; different cells run
//! in parallel on the blocking pool; a slow client holds only its own connection's
//! task (axum on tokio), and its body is read before any lock is taken.
//!
//! A failure report names the failed leaf by BT.CPP's `fullPath()` (mapped back with
//! [`crate::bt::btcpp`]) or by its ID and ports, the attachments the executor has seen
//! made, and optionally the fault kind it observed. The server turns it into an
//! `Observation`, asks the KB's rules (`Reasoner`) for the class and the repair
//! with the attempts so far, and answers what to do: `resume` (re-tick the root: every
//! step is guarded by its postcondition), `replace-tree` (a replan's tree), or `stop`.

mod cell;

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, RwLock};
use std::time::Duration;

use axum::Router;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, Path, Query, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use serde_json::{Value, json};
use tokio::sync::Mutex;

use crate::diag::Diagnostic;
use crate::kb::QueryFormat;
use crate::kb::query_stream::QueryLimits;
use crate::workspace::{Failure, Workspace};
use cell::Cell;

/// How the server runs.
#[derive(Clone, Debug)]
pub struct Settings {
    pub bind: SocketAddr,
    /// Request bodies larger than this many bytes are refused (413).
    pub max_body: usize,
    /// Cells held at once; posting one more is refused (503) until one is deleted.
    pub max_missions: usize,
    /// Bounds of `POST /query`.
    pub query: QueryLimits,
    /// Decisions for one contingency before the server stops it safely.
    pub max_decisions: usize,
    /// The statistics of past episodes every mission decides with (read once, at
    /// start: `--episodes`, `--kb-endpoint`).
    pub learning: Option<Arc<crate::episodes::stats::Learning>>,
    /// Called after each decision, on a blocking thread (`--record-to`).
    pub on_decision: Option<DecisionHook>,
}

/// A callback on each decision the server sends.
#[derive(Clone)]
pub struct DecisionHook(pub Arc<dyn Fn(&crate::episodes::Served) + Send + Sync>);

impl std::fmt::Debug for DecisionHook {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("DecisionHook")
    }
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            bind: SocketAddr::from(([127, 0, 0, 1], 7700)),
            max_body: 4 << 20,
            max_missions: 64,
            query: QueryLimits {
                exit_when_stuck: None,
                ..QueryLimits::default()
            },
            max_decisions: 16,
            learning: None,
            on_decision: None,
        }
    }
}

struct App {
    ws: Workspace,
    settings: Settings,
    cells: RwLock<HashMap<String, Arc<Mutex<Cell>>>>,
    next: AtomicU64,
}

type Shared = Arc<App>;

/// An HTTP error with a JSON body `{"error": {"code", "message", "hint"}}`, or the
/// diagnostics of an invalid input `{"errors": [...]}`.
struct HttpError {
    status: StatusCode,
    body: Value,
}

impl HttpError {
    fn new(status: StatusCode, code: &str, message: impl Into<String>, hint: &str) -> HttpError {
        HttpError {
            status,
            body: json!({"error": {"code": code, "message": message.into(), "hint": hint}}),
        }
    }

    fn not_found(id: &str) -> HttpError {
        HttpError::new(
            StatusCode::NOT_FOUND,
            "unknown-mission",
            format!("no mission `{id}` is held by this server"),
            "POST the mission's YAML to /missions first, and use the id it answers",
        )
    }

    fn from_failure(f: Failure) -> HttpError {
        match f {
            Failure::Invalid(ds) => HttpError {
                status: StatusCode::UNPROCESSABLE_ENTITY,
                body: json!({"errors": ds.iter().map(Diagnostic::to_json).collect::<Vec<_>>()}),
            },
            Failure::Limit(d) => HttpError {
                status: StatusCode::UNPROCESSABLE_ENTITY,
                body: json!({"errors": [d.to_json()]}),
            },
            Failure::Reported(code) => HttpError::new(
                StatusCode::INTERNAL_SERVER_ERROR,
                "internal",
                format!("failed (code {code})"),
                "",
            ),
            Failure::Internal(e) => HttpError::new(
                StatusCode::INTERNAL_SERVER_ERROR,
                "internal",
                e,
                "this is a bug in asmkb; please report it with the request",
            ),
        }
    }

    fn body_rejected(r: BytesRejection, max: usize) -> HttpError {
        let status = r.status();
        if status == StatusCode::PAYLOAD_TOO_LARGE {
            HttpError::new(
                status,
                "body-too-large",
                format!("the request body is larger than {max} bytes"),
                "send a smaller body, or start the server with a larger --max-body",
            )
        } else {
            HttpError::new(
                status,
                "bad-body",
                r.body_text(),
                "send the body whole, as UTF-8",
            )
        }
    }
}

impl IntoResponse for HttpError {
    fn into_response(self) -> Response {
        (self.status, axum::Json(self.body)).into_response()
    }
}

type Reply = Result<Response, HttpError>;

fn utf8(body: Result<Bytes, BytesRejection>, max: usize) -> Result<String, HttpError> {
    let bytes = body.map_err(|r| HttpError::body_rejected(r, max))?;
    String::from_utf8(bytes.to_vec()).map_err(|e| {
        HttpError::new(
            StatusCode::BAD_REQUEST,
            "invalid-utf8",
            format!(
                "the request body is not UTF-8 (at byte {})",
                e.utf8_error().valid_up_to()
            ),
            "send the body as UTF-8",
        )
    })
}

/// Runs `f` on the blocking pool (the pipeline is CPU work), a panic an internal error.
async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, HttpError> + Send + 'static,
) -> Result<T, HttpError> {
    tokio::task::spawn_blocking(f).await.map_err(|e| {
        HttpError::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            format!("the request's work failed: {e}"),
            "this is a bug in asmkb; please report it with the request",
        )
    })?
}

fn cell_of(app: &App, id: &str) -> Result<Arc<Mutex<Cell>>, HttpError> {
    let cells = app.cells.read().unwrap_or_else(|p| p.into_inner());
    cells
        .get(id)
        .cloned()
        .ok_or_else(|| HttpError::not_found(id))
}

async fn health() -> Response {
    axum::Json(json!({"status": "ok", "version": env!("CARGO_PKG_VERSION")})).into_response()
}

async fn post_mission(State(app): State<Shared>, body: Result<Bytes, BytesRejection>) -> Reply {
    let text = utf8(body, app.settings.max_body)?;
    {
        let cells = app.cells.read().unwrap_or_else(|p| p.into_inner());
        if cells.len() >= app.settings.max_missions {
            return Err(HttpError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                "too-many-missions",
                format!(
                    "the server holds {} missions, its limit",
                    app.settings.max_missions
                ),
                "DELETE /missions/{id} of a finished cell, or start the server with a larger --max-missions",
            ));
        }
    }
    let ws = app.ws.clone();
    let learning = app.settings.learning.clone();
    let cell = blocking(move || {
        Cell::new(&ws, &text, learning.as_deref()).map_err(HttpError::from_failure)
    })
    .await?;
    // numbered once the mission is accepted: a refused one takes no id
    let id = format!("m{}", app.next.fetch_add(1, Ordering::Relaxed));
    let name = cell.name.clone();
    let warnings: Vec<Value> = cell.warnings.iter().map(Diagnostic::to_json).collect();
    app.cells
        .write()
        .unwrap_or_else(|p| p.into_inner())
        .insert(id.clone(), Arc::new(Mutex::new(cell)));
    let mut r = (
        StatusCode::CREATED,
        axum::Json(json!({"id": id, "name": name, "warnings": warnings})),
    )
        .into_response();
    if let Ok(v) = HeaderValue::from_str(&format!("/missions/{id}")) {
        r.headers_mut().insert(header::LOCATION, v);
    }
    Ok(r)
}

fn revision_of(q: &HashMap<String, String>) -> Result<Option<usize>, HttpError> {
    match q.get("revision") {
        None => Ok(None),
        Some(v) => v.parse().map(Some).map_err(|_| {
            HttpError::new(
                StatusCode::BAD_REQUEST,
                "bad-revision",
                format!("`revision={v}` is not a revision number"),
                "give ?revision=0 for the nominal version, or leave it out for the latest",
            )
        }),
    }
}

fn with_etag(mut r: Response, id: &str, revision: usize, headers: &HeaderMap) -> Response {
    let tag = format!("\"{id}-{revision}\"");
    if headers
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.split(',').any(|t| t.trim() == tag))
    {
        r = StatusCode::NOT_MODIFIED.into_response();
    }
    if let Ok(v) = HeaderValue::from_str(&tag) {
        r.headers_mut().insert(header::ETAG, v);
    }
    r
}

async fn get_plan(
    State(app): State<Shared>,
    Path(id): Path<String>,
    Query(q): Query<HashMap<String, String>>,
    headers: HeaderMap,
) -> Reply {
    let rev = revision_of(&q)?;
    let cell = cell_of(&app, &id)?;
    let cell = cell.lock().await;
    let (n, r) = cell.revision(rev)?;
    let mut plan = r.plan_json.clone();
    plan["revision"] = json!(n);
    Ok(with_etag(
        axum::Json(plan).into_response(),
        &id,
        n,
        &headers,
    ))
}

async fn get_tree(
    State(app): State<Shared>,
    Path(id): Path<String>,
    Query(q): Query<HashMap<String, String>>,
    headers: HeaderMap,
) -> Reply {
    let rev = revision_of(&q)?;
    let cell = cell_of(&app, &id)?;
    let cell = cell.lock().await;
    let (n, r) = cell.revision(rev)?;
    let mut resp = r.xml.clone().into_response();
    resp.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/xml"),
    );
    if let Ok(v) = HeaderValue::from_str(&n.to_string()) {
        resp.headers_mut().insert("x-asmkb-revision", v);
    }
    Ok(with_etag(resp, &id, n, &headers))
}

async fn get_leaves(
    State(app): State<Shared>,
    Path(id): Path<String>,
    Query(q): Query<HashMap<String, String>>,
) -> Reply {
    let rev = revision_of(&q)?;
    let cell = cell_of(&app, &id)?;
    let cell = cell.lock().await;
    let (n, r) = cell.revision(rev)?;
    let leaves: Vec<Value> = r
        .leaves
        .iter()
        .map(|l| {
            json!({
                "path": l.path,
                "uid": l.uid,
                "id": l.id,
                "kind": format!("{:?}", l.kind),
                "ports": l.ports.iter().map(|(k, v)| (k.clone(), json!(v))).collect::<serde_json::Map<String, Value>>(),
            })
        })
        .collect();
    Ok(axum::Json(json!({"revision": n, "leaves": leaves})).into_response())
}

async fn post_failure(
    State(app): State<Shared>,
    Path(id): Path<String>,
    body: Result<Bytes, BytesRejection>,
) -> Reply {
    let text = utf8(body, app.settings.max_body)?;
    let report: Value = serde_json::from_str(&text).map_err(|e| {
        HttpError::new(
            StatusCode::BAD_REQUEST,
            "bad-json",
            format!("the failure report is not JSON: {e}"),
            r#"send {"node": {"path", "id", "ports"}, "done": [...], "symptom": optional}"#,
        )
    })?;
    let cell = cell_of(&app, &id)?;
    let guard = cell.lock_owned().await;
    let max = app.settings.max_decisions;
    let hook = app.settings.on_decision.clone();
    let answer = blocking(move || {
        let mut guard = guard;
        let started = std::time::SystemTime::now();
        let answer = guard.failure(&report, max)?;
        if let Some(h) = hook {
            let (mission, mission_graph, part_types) = guard.identity();
            (h.0)(&crate::episodes::Served {
                mission,
                mission_graph,
                part_types,
                answer: answer.clone(),
                started,
                ended: std::time::SystemTime::now(),
            });
        }
        Ok(answer)
    })
    .await?;
    Ok(axum::Json(answer).into_response())
}

async fn delete_mission(State(app): State<Shared>, Path(id): Path<String>) -> Reply {
    let removed = app
        .cells
        .write()
        .unwrap_or_else(|p| p.into_inner())
        .remove(&id);
    match removed {
        Some(_) => Ok(StatusCode::NO_CONTENT.into_response()),
        None => Err(HttpError::not_found(&id)),
    }
}

async fn post_query(
    State(app): State<Shared>,
    Query(q): Query<HashMap<String, String>>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Reply {
    let text = utf8(body, app.settings.max_body)?;
    let ctype = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("application/sparql-query");
    if !ctype.starts_with("application/sparql-query") && !ctype.starts_with("text/plain") {
        return Err(HttpError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "bad-content-type",
            format!("a query body of type `{ctype}`"),
            "send the query text with Content-Type: application/sparql-query",
        ));
    }
    let limits = app.settings.query;
    let out = match q.get("mission") {
        Some(mid) => {
            let cell = cell_of(&app, mid)?;
            let guard = cell.lock_owned().await;
            blocking(move || guard.query(&text, &limits)).await?
        }
        None => {
            let ws = app.ws.clone();
            blocking(move || cell::query_kb(&ws, &text, &limits)).await?
        }
    };
    let mut r = out.into_response();
    r.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/sparql-results+json"),
    );
    Ok(r)
}

async fn not_found() -> HttpError {
    HttpError::new(
        StatusCode::NOT_FOUND,
        "no-route",
        "no such endpoint",
        "see docs/SERVICE.md: /health, /missions, /missions/{id}/plan|tree|leaves|failures, /query",
    )
}

/// The server's routes over `ws` (for tests and embedders; [`serve`] binds them).
fn router(app: Shared) -> Router {
    let max = app.settings.max_body;
    Router::new()
        .route("/health", get(health))
        .route("/missions", post(post_mission))
        .route("/missions/{id}", axum::routing::delete(delete_mission))
        .route("/missions/{id}/plan", get(get_plan))
        .route("/missions/{id}/tree", get(get_tree))
        .route("/missions/{id}/leaves", get(get_leaves))
        .route("/missions/{id}/failures", post(post_failure))
        .route("/query", post(post_query))
        .fallback(not_found)
        .layer(DefaultBodyLimit::max(max))
        .with_state(app)
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
}

/// Binds `settings.bind` and serves until SIGINT or SIGTERM; `ready` is called with
/// the bound address (port 0 picks a free one) before the first request is taken.
pub fn serve(
    ws: Workspace,
    settings: Settings,
    ready: impl FnOnce(SocketAddr),
) -> Result<(), Failure> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| Failure::Internal(format!("cannot start the server's runtime: {e}")))?;
    rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind(settings.bind)
            .await
            .map_err(|e| {
                Failure::from(
                    Diagnostic::error("io", format!("cannot bind {}: {e}", settings.bind)).hint(
                        "choose another address with --bind HOST:PORT (port 0 picks a free one)",
                    ),
                )
            })?;
        let addr = listener
            .local_addr()
            .map_err(|e| Failure::Internal(e.to_string()))?;
        let app = Arc::new(App {
            ws,
            settings,
            cells: RwLock::new(HashMap::new()),
            next: AtomicU64::new(1),
        });
        ready(addr);
        axum::serve(listener, router(app))
            .with_graceful_shutdown(shutdown_signal())
            .await
            .map_err(|e| Failure::Internal(format!("the server stopped: {e}")))
    })?;
    // the blocking pool's work in flight is given a moment to finish
    rt.shutdown_timeout(Duration::from_secs(5));
    Ok(())
}

/// The query format of `POST /query`'s answers.
const QUERY_FORMAT: QueryFormat = QueryFormat::Json;
