//! The web UI's HTTP side: embedded static files, login, the live state (snapshot and
//! Server-Sent Events of incremental updates) and the command endpoints.
//!
//! | method, path | access | what |
//! |---|---|---|
//! | GET `/`, `/app.js`, `/style.css` | anyone | the UI (embedded in the binary) |
//! | GET `/api/session` | anyone | logged in? operator, CSRF token, read-only view? this console's node name |
//! | POST `/api/login` `{operator, password}` | anyone (throttled) | sets the session cookie |
//! | POST `/api/logout` | session | ends it |
//! | GET `/api/state` | view | full snapshot (JSON) |
//! | GET `/api/events` | view | SSE: a snapshot, then only what changed |
//! | POST `/api/robots/{id}/teleop` `{v_mps, omega_radps}` | operator + CSRF | twist with expiry |
//! | POST `/api/robots/{id}/mission` `{command, x_m?, y_m?}` | operator + CSRF | explore, pause, return_home, go_to, estop, clear_estop |
//! | POST `/api/estop_all` | operator + CSRF | e-stop every robot seen |
//! | GET `/api/export/objects.csv` | view | objects of interest, CSV (map-frame metres) |
//! | GET `/api/export/objects.geojson` | view | objects of interest, GeoJSON (map-frame metres) |
//! | GET `/api/export/report.json` | view | the mission report |
//! | GET `/api/export/map.pgm`, `map.yaml`, `map.png` | view | the global map (ROS map_server, PNG) |
//! | POST `/api/marks` `{kind, x_m, y_m, radius_m?, label?, for_robot?}` | operator + CSRF | place a map mark |
//! | POST `/api/marks/{id}/remove` | operator + CSRF | take a mark off the map |
//! | GET `/api/constraints` | view | the master's inter-robot constraints (merge review), or null |
//! | POST `/api/constraints/{id}/reject`, `/restore` | operator + CSRF | a `ConstraintDecision` to the mesh (`id` as `1.4-3.17`) |
//!
//! "view" is a session, or nothing when `auth.read_only_view` is set.

use std::convert::Infallible;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::Json;
use axum::Router;
use axum::extract::{ConnectInfo, Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use futures_util::Stream;
use meshslam_wire::{
    Command, ConstraintDecision, Frame, MapMark, MarkKind, MissionCommand, NodeId, RobotId,
};
use serde::{Deserialize, Serialize};
use tracing::{info, warn};

use meshslam_agent::clock::Clock;

use crate::auth::{AccessError, Auth, CSRF_HEADER, LoginError, SESSION_COOKIE};
use crate::config::ConsoleTeleopConfig;
use crate::export;
use crate::mesh::CommandSender;
use crate::pacing::Pacer;
use crate::sampling::ScanDemand;
use crate::state::{Cursor, MissionState, parse_constraint_id};
use crate::web;

/// Largest request body accepted (login and commands are tiny).
const MAX_BODY_BYTES: usize = 4096;

/// Everything the handlers share.
#[derive(Debug)]
pub struct App {
    pub auth: Mutex<Auth>,
    pub state: Arc<Mutex<MissionState>>,
    pub commands: Arc<CommandSender>,
    /// The clock the state's times are in (the recorded time when replaying).
    pub state_clock: Arc<dyn Clock>,
    pub teleop: ConsoleTeleopConfig,
    pub update_period: Duration,
    /// Each event stream's byte budget (`ui.stream_budget_bytes_per_s`, 0: unpaced).
    pub stream_budget_bytes_per_s: u64,
    /// The recording being replayed, or the simulation feeding the console (`None`: live
    /// on the mesh).
    pub replay_of: Option<String>,
    pub mission: String,
    /// Becomes `true` when the console stops: open event streams end, so the server's
    /// graceful shutdown does not wait for browsers to go away.
    pub shutdown: tokio::sync::watch::Receiver<bool>,
    /// Numbers this console's marks: `console_id << 20 | n`.
    pub mark_seq: std::sync::atomic::AtomicU32,
    /// Open live views want raw scans (see [`crate::sampling`]).
    pub scan_demand: Arc<ScanDemand>,
}

/// The console's router.
pub fn router(app: Arc<App>) -> Router {
    Router::new()
        .route(
            "/",
            get(|h: HeaderMap| async move { static_file("index.html", &h) }),
        )
        .route(
            "/app.js",
            get(|h: HeaderMap| async move { static_file("app.js", &h) }),
        )
        .route(
            "/style.css",
            get(|h: HeaderMap| async move { static_file("style.css", &h) }),
        )
        .route("/api/session", get(session_info))
        .route("/api/login", post(login))
        .route("/api/logout", post(logout))
        .route("/api/state", get(snapshot))
        .route("/api/events", get(events))
        .route("/api/robots/{id}/teleop", post(teleop))
        .route("/api/robots/{id}/mission", post(mission))
        .route("/api/estop_all", post(estop_all))
        .route("/api/export/objects.csv", get(export_oois_csv))
        .route("/api/export/objects.geojson", get(export_oois_geojson))
        .route("/api/export/report.json", get(export_report))
        .route("/api/export/map.pgm", get(export_map_pgm))
        .route("/api/export/map.yaml", get(export_map_yaml))
        .route("/api/export/map.png", get(export_map_png))
        .route("/api/marks", post(add_mark))
        .route("/api/marks/{id}/remove", post(remove_mark))
        .route("/api/constraints", get(list_constraints))
        .route("/api/constraints/{id}/reject", post(reject_constraint))
        .route("/api/constraints/{id}/restore", post(restore_constraint))
        .layer(axum::extract::DefaultBodyLimit::max(MAX_BODY_BYTES))
        .with_state(app)
}

/// A UI file, gzip-compressed when the browser accepts it.
fn static_file(name: &str, request: &HeaderMap) -> Response {
    let Some(file) = web::file(name) else {
        return StatusCode::NOT_FOUND.into_response();
    };
    let headers = [
        (header::CONTENT_TYPE, file.content_type),
        (header::CACHE_CONTROL, "no-cache"),
        (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
        (header::VARY, "accept-encoding"),
    ];
    let accepts_gzip = request
        .get_all(header::ACCEPT_ENCODING)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|coding| {
            let mut parts = coding.split(';');
            let name = parts.next().unwrap_or("").trim();
            // "gzip;q=0" refuses it.
            let refused = parts.any(|p| p.trim().replace(' ', "") == "q=0");
            name.eq_ignore_ascii_case("gzip") && !refused
        });
    match file.gzipped() {
        Some(gz) if accepts_gzip => {
            (headers, [(header::CONTENT_ENCODING, "gzip")], gz).into_response()
        }
        _ => (headers, file.body).into_response(),
    }
}

#[derive(Debug, Serialize)]
struct ErrorBody {
    error: String,
}

fn error(status: StatusCode, message: impl Into<String>) -> Response {
    (
        status,
        Json(ErrorBody {
            error: message.into(),
        }),
    )
        .into_response()
}

fn access_error(err: AccessError) -> Response {
    let status = match err {
        AccessError::NotLoggedIn => StatusCode::UNAUTHORIZED,
        AccessError::BadCsrf => StatusCode::FORBIDDEN,
        AccessError::RateLimited => StatusCode::TOO_MANY_REQUESTS,
    };
    error(status, err.to_string())
}

/// The session token from the `Cookie` header(s).
fn session_token(headers: &HeaderMap) -> Option<String> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|pair| pair.trim().split_once('='))
        .find(|(name, _)| *name == SESSION_COOKIE)
        .map(|(_, value)| value.to_owned())
}

fn csrf_token(headers: &HeaderMap) -> Option<String> {
    headers
        .get(CSRF_HEADER)
        .and_then(|v| v.to_str().ok())
        .map(str::to_owned)
}

fn now_ns(app: &App) -> u64 {
    app.commands.now_ns()
}

/// Whether this request may watch.
fn may_view(app: &App, headers: &HeaderMap) -> Result<(), Response> {
    let now = now_ns(app);
    let mut auth = app
        .auth
        .lock()
        .map_err(|_| error(StatusCode::INTERNAL_SERVER_ERROR, "auth state poisoned"))?;
    if auth.read_only_view() {
        return Ok(());
    }
    auth.session(session_token(headers).as_deref(), now)
        .map(|_| ())
        .map_err(access_error)
}

/// Authorises a command; returns the operator's name.
fn may_command(app: &App, headers: &HeaderMap, rate_limited: bool) -> Result<String, Response> {
    let now = now_ns(app);
    let mut auth = app
        .auth
        .lock()
        .map_err(|_| error(StatusCode::INTERNAL_SERVER_ERROR, "auth state poisoned"))?;
    let token = session_token(headers);
    let csrf = csrf_token(headers);
    let result = auth.authorize_command(token.as_deref(), csrf.as_deref(), now);
    match result {
        Err(AccessError::RateLimited) if !rate_limited => {
            // E-stops are never rate limited; the session and CSRF checks still passed.
            auth.session(token.as_deref(), now)
                .map(|s| s.operator.clone())
                .map_err(access_error)
        }
        other => other.map_err(access_error),
    }
}

#[derive(Debug, Serialize)]
struct SessionInfo {
    logged_in: bool,
    operator: Option<String>,
    csrf_token: Option<String>,
    read_only_view: bool,
    /// The recording being replayed or the simulation shown (commands are refused), or
    /// null when live.
    replay_of: Option<String>,
    /// This console's node name on the mesh (`console-1`), for the topology view.
    node: String,
}

async fn session_info(State(app): State<Arc<App>>, headers: HeaderMap) -> Response {
    let now = now_ns(&app);
    let Ok(mut auth) = app.auth.lock() else {
        return error(StatusCode::INTERNAL_SERVER_ERROR, "auth state poisoned");
    };
    let read_only_view = auth.read_only_view();
    let info = match auth.session(session_token(&headers).as_deref(), now) {
        Ok(s) => SessionInfo {
            logged_in: true,
            operator: Some(s.operator.clone()),
            csrf_token: Some(s.csrf_token.clone()),
            read_only_view,
            replay_of: app.replay_of.clone(),
            node: app.commands.me().to_string(),
        },
        Err(_) => SessionInfo {
            logged_in: false,
            operator: None,
            csrf_token: None,
            read_only_view,
            replay_of: app.replay_of.clone(),
            node: app.commands.me().to_string(),
        },
    };
    Json(info).into_response()
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LoginBody {
    operator: String,
    password: String,
}

#[derive(Debug, Serialize)]
struct LoginReply {
    operator: String,
    csrf_token: String,
}

async fn login(
    State(app): State<Arc<App>>,
    ConnectInfo(from): ConnectInfo<SocketAddr>,
    Json(body): Json<LoginBody>,
) -> Response {
    let now = now_ns(&app);
    let app2 = app.clone();
    // Argon2 verification takes tens of milliseconds of CPU: off the async threads.
    let result = tokio::task::spawn_blocking(move || {
        app2.auth
            .lock()
            .map_err(|_| LoginError::WrongCredentials)
            .and_then(|mut auth| auth.login(from.ip(), &body.operator, &body.password, now))
    })
    .await;
    match result {
        Ok(Ok((token, session))) => {
            info!(operator = %session.operator, %from, "operator logged in");
            let cookie = format!("{SESSION_COOKIE}={token}; HttpOnly; SameSite=Strict; Path=/");
            let mut response = Json(LoginReply {
                operator: session.operator,
                csrf_token: session.csrf_token,
            })
            .into_response();
            if let Ok(value) = HeaderValue::from_str(&cookie) {
                response.headers_mut().insert(header::SET_COOKIE, value);
            }
            response
        }
        Ok(Err(err)) => {
            warn!(%from, %err, "login refused");
            let status = match err {
                LoginError::WrongCredentials => StatusCode::UNAUTHORIZED,
                LoginError::LockedOut { .. } => StatusCode::TOO_MANY_REQUESTS,
                LoginError::NoPasswordConfigured => StatusCode::SERVICE_UNAVAILABLE,
            };
            error(status, err.to_string())
        }
        Err(err) => error(
            StatusCode::INTERNAL_SERVER_ERROR,
            format!("login task failed: {err}"),
        ),
    }
}

async fn logout(State(app): State<Arc<App>>, headers: HeaderMap) -> Response {
    if let Some(token) = session_token(&headers)
        && let Ok(mut auth) = app.auth.lock()
    {
        auth.logout(&token);
    }
    let mut response = StatusCode::NO_CONTENT.into_response();
    let expired = format!("{SESSION_COOKIE}=; HttpOnly; SameSite=Strict; Path=/; Max-Age=0");
    if let Ok(value) = HeaderValue::from_str(&expired) {
        response.headers_mut().insert(header::SET_COOKIE, value);
    }
    response
}

async fn snapshot(State(app): State<Arc<App>>, headers: HeaderMap) -> Response {
    if let Err(response) = may_view(&app, &headers) {
        return response;
    }
    let now = app.state_clock.now_ns();
    let Ok(state) = app.state.lock() else {
        return error(StatusCode::INTERNAL_SERVER_ERROR, "state poisoned");
    };
    Json(state.delta_since(&mut Cursor::default(), now)).into_response()
}

async fn events(State(app): State<Arc<App>>, headers: HeaderMap) -> Response {
    if let Err(response) = may_view(&app, &headers) {
        return response;
    }
    Sse::new(delta_stream(app))
        .keep_alive(KeepAlive::new().interval(Duration::from_secs(10)))
        .into_response()
}

/// One SSE event per update period in which something changed, paced to the stream's
/// byte budget ([`Pacer`]: while the budget is spent the stream waits, and the next event
/// carries everything that changed meanwhile).
fn delta_stream(app: Arc<App>) -> impl Stream<Item = Result<Event, Infallible>> {
    let mut interval = tokio::time::interval(app.update_period);
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let shutdown = app.shutdown.clone();
    // The live view shows scans: the console takes them from the mesh while it is open.
    let viewer = app.scan_demand.viewer();
    // One second of budget as the burst: a snapshot may overdraw it, then the stream
    // waits until the debt is paid.
    let pacer = Pacer::new(app.stream_budget_bytes_per_s, app.stream_budget_bytes_per_s);
    futures_util::stream::unfold(
        (app, Cursor::default(), interval, shutdown, viewer, pacer),
        |(app, mut cursor, mut interval, mut shutdown, viewer, mut pacer)| async move {
            loop {
                if *shutdown.borrow() {
                    return None;
                }
                tokio::select! {
                    _ = interval.tick() => {}
                    // A closed sender also means the console is going away.
                    _ = shutdown.changed() => return None,
                }
                let wait = pacer.wait(Instant::now());
                if !wait.is_zero() {
                    tokio::select! {
                        _ = tokio::time::sleep(wait) => {}
                        _ = shutdown.changed() => return None,
                    }
                }
                let now = app.state_clock.now_ns();
                let json = {
                    let Ok(state) = app.state.lock() else {
                        return None;
                    };
                    if !state.has_news_for(&cursor) {
                        continue;
                    }
                    // Scans get what the budget holds beyond a reserve for the rest.
                    let scan_bytes = pacer.spare_bytes(Instant::now());
                    serde_json::to_string(&state.delta_within(&mut cursor, now, scan_bytes))
                };
                match json {
                    Ok(data) => {
                        pacer.paid(Instant::now(), data.len());
                        return Some((
                            Ok(Event::default().event("delta").data(data)),
                            (app, cursor, interval, shutdown, viewer, pacer),
                        ));
                    }
                    Err(err) => {
                        warn!(%err, "cannot serialise a UI update");
                        return None;
                    }
                }
            }
        },
    )
}

fn parse_robot(id: &str) -> Result<RobotId, Response> {
    id.parse::<RobotId>()
        .map_err(|e| error(StatusCode::BAD_REQUEST, format!("robot id {id:?}: {e}")))
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TeleopBody {
    v_mps: f64,
    omega_radps: f64,
}

#[derive(Debug, Serialize)]
struct Sent {
    robot: u16,
    command: String,
}

async fn send(
    app: &App,
    robot: RobotId,
    command: Command,
    stamp_ns: u64,
    operator: &str,
) -> Response {
    match app.commands.send(robot, command, stamp_ns).await {
        Ok(()) => {
            tracing::debug!(robot = robot.0, ?command, operator, "command sent");
            Json(Sent {
                robot: robot.0,
                command: format!("{command:?}"),
            })
            .into_response()
        }
        Err(err) if app.replay_of.is_some() => error(StatusCode::CONFLICT, err),
        Err(err) => error(StatusCode::BAD_GATEWAY, err),
    }
}

async fn teleop(
    State(app): State<Arc<App>>,
    Path(id): Path<String>,
    headers: HeaderMap,
    Json(body): Json<TeleopBody>,
) -> Response {
    let operator = match may_command(&app, &headers, true) {
        Ok(o) => o,
        Err(r) => return r,
    };
    let robot = match parse_robot(&id) {
        Ok(r) => r,
        Err(r) => return r,
    };
    if !(body.v_mps.is_finite() && body.omega_radps.is_finite()) {
        return error(
            StatusCode::BAD_REQUEST,
            "v_mps and omega_radps must be finite",
        );
    }
    let t = app.teleop;
    let now = now_ns(&app);
    let command = Command::Teleop {
        v_mps: body.v_mps.clamp(-t.max_speed_mps, t.max_speed_mps) as f32,
        omega_radps: body.omega_radps.clamp(-t.max_turn_radps, t.max_turn_radps) as f32,
        expires_at_ns: now + t.ttl_ms * 1_000_000,
    };
    send(&app, robot, command, now, &operator).await
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MissionBody {
    command: String,
    #[serde(default)]
    x_m: Option<f64>,
    #[serde(default)]
    y_m: Option<f64>,
}

fn mission_command(body: &MissionBody) -> Result<MissionCommand, String> {
    Ok(match body.command.as_str() {
        "explore" => MissionCommand::Explore,
        "pause" => MissionCommand::Pause,
        "return_home" => MissionCommand::ReturnHome,
        "estop" => MissionCommand::EStop,
        "clear_estop" => MissionCommand::ClearEStop,
        "go_to" => match (body.x_m, body.y_m) {
            (Some(x), Some(y)) if x.is_finite() && y.is_finite() => MissionCommand::GoTo {
                x_m: x as f32,
                y_m: y as f32,
            },
            _ => return Err("go_to needs finite x_m and y_m".to_owned()),
        },
        other => {
            return Err(format!(
                "unknown command {other:?} (explore, pause, return_home, go_to, estop, clear_estop)"
            ));
        }
    })
}

async fn mission(
    State(app): State<Arc<App>>,
    Path(id): Path<String>,
    headers: HeaderMap,
    Json(body): Json<MissionBody>,
) -> Response {
    let command = match mission_command(&body) {
        Ok(c) => c,
        Err(e) => return error(StatusCode::BAD_REQUEST, e),
    };
    let operator = match may_command(&app, &headers, command != MissionCommand::EStop) {
        Ok(o) => o,
        Err(r) => return r,
    };
    let robot = match parse_robot(&id) {
        Ok(r) => r,
        Err(r) => return r,
    };
    info!(robot = robot.0, ?command, %operator, "mission command");
    send(
        &app,
        robot,
        Command::Mission(command),
        now_ns(&app),
        &operator,
    )
    .await
}

#[derive(Debug, Serialize)]
struct EStopAll {
    robots: Vec<u16>,
    failed: Vec<u16>,
}

async fn estop_all(State(app): State<Arc<App>>, headers: HeaderMap) -> Response {
    let operator = match may_command(&app, &headers, false) {
        Ok(o) => o,
        Err(r) => return r,
    };
    let robots = match app.state.lock() {
        Ok(s) => s.robot_ids(),
        Err(_) => return error(StatusCode::INTERNAL_SERVER_ERROR, "state poisoned"),
    };
    warn!(%operator, ?robots, "E-STOP ALL");
    let mut failed = Vec::new();
    for &id in &robots {
        if let Err(err) = app
            .commands
            .send(
                RobotId(id),
                Command::Mission(MissionCommand::EStop),
                now_ns(&app),
            )
            .await
        {
            warn!(robot = id, %err, "e-stop not sent");
            failed.push(id);
        }
    }
    let status = if failed.is_empty() {
        StatusCode::OK
    } else {
        StatusCode::BAD_GATEWAY
    };
    (status, Json(EStopAll { robots, failed })).into_response()
}

/// A download: `body` (text or bytes) with its content type and a `Content-Disposition`
/// file name.
fn download(body: impl IntoResponse, content_type: &'static str, file_name: &str) -> Response {
    let disposition = format!("attachment; filename=\"{file_name}\"");
    let mut response = (
        [
            (header::CONTENT_TYPE, content_type),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response();
    if let Ok(value) = HeaderValue::from_str(&disposition) {
        response
            .headers_mut()
            .insert(header::CONTENT_DISPOSITION, value);
    }
    response
}

/// Runs `f` on the state for a viewer.
fn with_state<T>(
    app: &App,
    headers: &HeaderMap,
    f: impl FnOnce(&MissionState) -> T,
) -> Result<T, Response> {
    may_view(app, headers)?;
    let state = app
        .state
        .lock()
        .map_err(|_| error(StatusCode::INTERNAL_SERVER_ERROR, "state poisoned"))?;
    Ok(f(&state))
}

async fn export_oois_csv(State(app): State<Arc<App>>, headers: HeaderMap) -> Response {
    match with_state(&app, &headers, export::oois_csv) {
        Ok(csv) => download(
            csv,
            "text/csv; charset=utf-8",
            &format!("{}-objects.csv", app.mission),
        ),
        Err(r) => r,
    }
}

async fn export_oois_geojson(State(app): State<Arc<App>>, headers: HeaderMap) -> Response {
    match with_state(&app, &headers, export::oois_geojson) {
        Ok(json) => download(
            json.to_string(),
            "application/geo+json",
            &format!("{}-objects.geojson", app.mission),
        ),
        Err(r) => r,
    }
}

async fn export_report(State(app): State<Arc<App>>, headers: HeaderMap) -> Response {
    let now = app.state_clock.now_ns();
    let report = with_state(&app, &headers, |s| {
        serde_json::to_string_pretty(&export::mission_report(
            s,
            &app.mission,
            now,
            app.replay_of.clone(),
        ))
    });
    match report {
        Ok(Ok(json)) => download(
            json,
            "application/json",
            &format!("{}-report.json", app.mission),
        ),
        Ok(Err(err)) => error(StatusCode::INTERNAL_SERVER_ERROR, err.to_string()),
        Err(r) => r,
    }
}

/// The global map rendered for export, or the response explaining why not.
fn map_raster(app: &App, headers: &HeaderMap) -> Result<crate::map::Raster, Response> {
    match with_state(app, headers, |s| s.global_map().raster())? {
        Ok(Some(raster)) => Ok(raster),
        Ok(None) => Err(error(
            StatusCode::NOT_FOUND,
            "no global map yet (the master has not published one)",
        )),
        Err(why) => Err(error(StatusCode::INTERNAL_SERVER_ERROR, why)),
    }
}

async fn export_map_pgm(State(app): State<Arc<App>>, headers: HeaderMap) -> Response {
    match map_raster(&app, &headers) {
        Ok(r) => download(
            r.pgm(),
            "image/x-portable-graymap",
            &format!("{}-map.pgm", app.mission),
        ),
        Err(r) => r,
    }
}

async fn export_map_yaml(State(app): State<Arc<App>>, headers: HeaderMap) -> Response {
    match map_raster(&app, &headers) {
        Ok(r) => download(
            r.yaml(&format!("{}-map.pgm", app.mission)),
            "application/yaml",
            &format!("{}-map.yaml", app.mission),
        ),
        Err(r) => r,
    }
}

async fn export_map_png(State(app): State<Arc<App>>, headers: HeaderMap) -> Response {
    match map_raster(&app, &headers).map(|r| r.png()) {
        Ok(Ok(png)) => download(png, "image/png", &format!("{}-map.png", app.mission)),
        Ok(Err(why)) => error(StatusCode::INTERNAL_SERVER_ERROR, why),
        Err(r) => r,
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MarkBody {
    kind: String,
    x_m: f64,
    y_m: f64,
    #[serde(default)]
    radius_m: Option<f64>,
    #[serde(default)]
    label: Option<String>,
    /// The robot the mark is for (checked by [`mark_robot`]); absent or null: none.
    #[serde(default)]
    for_robot: Option<serde_json::Value>,
}

/// The robot a mark names: `for_robot` absent or null is none (a goal for no robot goes
/// to the robot the master's task split hands it to); otherwise a robot id, 1 ..= 65535 (ids start at 1; the console
/// caps how many robots it tracks, not their ids). Taken as a JSON value so that a bad one
/// is a 400 naming the field rather than the JSON extractor's generic 422.
fn mark_robot(value: Option<&serde_json::Value>) -> Result<Option<RobotId>, String> {
    let Some(value) = value else {
        return Ok(None);
    };
    value
        .as_u64()
        .and_then(|n| u16::try_from(n).ok())
        .filter(|&n| n >= 1)
        .map(|n| Some(RobotId(n)))
        .ok_or_else(|| {
            format!(
                "for_robot must be a robot id in 1..={} or null (no robot), got {value}",
                u16::MAX
            )
        })
}

fn mark_kind(name: &str) -> Result<MarkKind, String> {
    Ok(match name {
        "goal" => MarkKind::Goal,
        "dock" => MarkKind::Dock,
        "home" => MarkKind::Home,
        "danger_zone" => MarkKind::DangerZone,
        other => {
            return Err(format!(
                "unknown mark kind {other:?} (goal, dock, home, danger_zone)"
            ));
        }
    })
}

/// Publishes `mark` and applies it to the state (the mesh echo applies it again, harmlessly).
async fn publish_mark(app: &App, mark: MapMark, operator: &str) -> Response {
    match app.commands.send_mark(&mark).await {
        Ok(()) => {
            info!(id = mark.id, kind = ?mark.kind, for_robot = ?mark.for_robot.map(|r| r.0), removed = mark.removed, %operator, "map mark");
            let now = app.state_clock.now_ns();
            let view = match app.state.lock() {
                Ok(mut s) => {
                    s.on_mark(app.commands.me(), &mark, now);
                    s.mark(mark.id).cloned()
                }
                Err(_) => return error(StatusCode::INTERNAL_SERVER_ERROR, "state poisoned"),
            };
            Json(view).into_response()
        }
        Err(err) if app.replay_of.is_some() => error(StatusCode::CONFLICT, err),
        Err(err) => error(StatusCode::BAD_GATEWAY, err),
    }
}

async fn add_mark(
    State(app): State<Arc<App>>,
    headers: HeaderMap,
    Json(body): Json<MarkBody>,
) -> Response {
    let operator = match may_command(&app, &headers, true) {
        Ok(o) => o,
        Err(r) => return r,
    };
    let kind = match mark_kind(&body.kind) {
        Ok(k) => k,
        Err(e) => return error(StatusCode::BAD_REQUEST, e),
    };
    let radius_m = body.radius_m.unwrap_or(if kind == MarkKind::DangerZone {
        1.0
    } else {
        0.0
    });
    if !(body.x_m.is_finite() && body.y_m.is_finite()) {
        return error(StatusCode::BAD_REQUEST, "x_m and y_m must be finite");
    }
    if !(0.0..=1000.0).contains(&radius_m) {
        return error(StatusCode::BAD_REQUEST, "radius_m must be in 0..=1000");
    }
    let for_robot = match mark_robot(body.for_robot.as_ref()) {
        Ok(r) => r,
        Err(e) => return error(StatusCode::BAD_REQUEST, e),
    };
    let label = body.label.unwrap_or_default();
    if label.len() > meshslam_wire::msg::mark::MAX_MARK_LABEL_BYTES {
        return error(
            StatusCode::BAD_REQUEST,
            format!(
                "label is longer than {} bytes",
                meshslam_wire::msg::mark::MAX_MARK_LABEL_BYTES
            ),
        );
    }
    let (frame, console) = match (app.state.lock(), app.commands.me()) {
        (Ok(s), NodeId::Console(id)) => (
            if s.global_map().header().is_some() {
                Frame::Global
            } else {
                Frame::Local
            },
            u32::from(id),
        ),
        _ => return error(StatusCode::INTERNAL_SERVER_ERROR, "state poisoned"),
    };
    let n = app
        .mark_seq
        .fetch_add(1, std::sync::atomic::Ordering::Relaxed)
        & 0xF_FFFF;
    let mark = MapMark {
        id: (console << 20) | n,
        kind,
        x_m: body.x_m as f32,
        y_m: body.y_m as f32,
        radius_m: radius_m as f32,
        frame,
        for_robot,
        label,
        removed: false,
    };
    publish_mark(&app, mark, &operator).await
}

async fn remove_mark(
    State(app): State<Arc<App>>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Response {
    let operator = match may_command(&app, &headers, true) {
        Ok(o) => o,
        Err(r) => return r,
    };
    let Ok(id) = id.parse::<u32>() else {
        return error(
            StatusCode::BAD_REQUEST,
            format!("mark id {id:?} is not a number"),
        );
    };
    let existing = match app.state.lock() {
        Ok(s) => s.mark(id).cloned(),
        Err(_) => return error(StatusCode::INTERNAL_SERVER_ERROR, "state poisoned"),
    };
    let Some(mut mark) = existing.and_then(|view| view.to_wire()) else {
        return error(StatusCode::NOT_FOUND, format!("no mark {id}"));
    };
    mark.removed = true;
    publish_mark(&app, mark, &operator).await
}

async fn list_constraints(State(app): State<Arc<App>>, headers: HeaderMap) -> Response {
    match with_state(&app, &headers, |s| s.constraints().cloned()) {
        Ok(list) => Json(list).into_response(),
        Err(r) => r,
    }
}

#[derive(Debug, Serialize)]
struct DecisionSent {
    id: String,
    reject: bool,
}

/// Sends the operator's decision on constraint `id` to the mesh (the master applies it).
async fn decide(app: &App, headers: &HeaderMap, id: &str, reject: bool) -> Response {
    let operator = match may_command(app, headers, true) {
        Ok(o) => o,
        Err(r) => return r,
    };
    let Some((a, b)) = parse_constraint_id(id) else {
        return error(
            StatusCode::BAD_REQUEST,
            format!("constraint id {id:?} is not <robot>.<seq>-<robot>.<seq> (two robots, a < b)"),
        );
    };
    match app
        .commands
        .send_decision(ConstraintDecision { a, b, reject })
        .await
    {
        Ok(()) => {
            info!(id, reject, %operator, "constraint decision");
            Json(DecisionSent {
                id: id.to_owned(),
                reject,
            })
            .into_response()
        }
        Err(err) if app.replay_of.is_some() => error(StatusCode::CONFLICT, err),
        Err(err) => error(StatusCode::BAD_GATEWAY, err),
    }
}

async fn reject_constraint(
    State(app): State<Arc<App>>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Response {
    decide(&app, &headers, &id, true).await
}

async fn restore_constraint(
    State(app): State<Arc<App>>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Response {
    decide(&app, &headers, &id, false).await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mark_names_no_robot_or_one_in_range() {
        use serde_json::json;
        assert_eq!(mark_robot(None), Ok(None));
        assert_eq!(mark_robot(Some(&json!(2))), Ok(Some(RobotId(2))));
        assert_eq!(mark_robot(Some(&json!(65535))), Ok(Some(RobotId(65535))));
        for bad in [
            json!(0),
            json!(-1),
            json!(65536),
            json!(2.5),
            json!("2"),
            json!([2]),
        ] {
            let err = mark_robot(Some(&bad)).unwrap_err();
            assert!(err.starts_with("for_robot must be"), "{bad}: {err}");
            assert!(err.ends_with(&bad.to_string()), "{bad}: {err}");
        }
    }
}
