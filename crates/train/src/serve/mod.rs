//! `vla serve`: a policy behind openpi's websocket protocol (`openpi_client`'s
//! `WebsocketClientPolicy` connects unchanged). On connect the server sends the policy's
//! metadata; then every binary message is one observation ([`protocol::observation`]) and is
//! answered with one chunk `{"actions": (K, 7)}`. A request that cannot be served (a missing key,
//! a wrong shape, a NaN state, a full queue) is answered with a text frame saying why, and the
//! connection stays open, so one client's bad input never costs it, or anyone else, the session.
//!
//! Clients are tokio tasks; inference runs on `workers` OS threads (the model is shared, each
//! query single-batch as in `vla eval`) fed by one bounded queue: a request that finds it full is
//! refused at once instead of waiting behind it. `GET /healthz` answers `200 OK` (openpi's path).
pub mod protocol;

use anyhow::{Context, Result};
use futures_util::{SinkExt, StreamExt};
use policy::{Action, LiberoObservation, Orientation, Session};
use std::net::SocketAddr;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::Instant;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio_tungstenite::tungstenite::protocol::Role;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::WebSocketStream;

/// How the server runs.
#[derive(Debug, Clone)]
pub struct Settings {
    pub addr: SocketAddr,
    /// Requests that may wait for an inference thread; one more is refused.
    pub queue: usize,
    /// Inference threads.
    pub workers: usize,
    pub orientation: Orientation,
}

/// What an inference thread answers: the chunk, or why not, with its inference time.
type Reply = std::result::Result<(Vec<Action>, f64), String>;

struct Job {
    obs: LiberoObservation,
    prompt: String,
    queued: Instant,
    reply: tokio::sync::oneshot::Sender<(Reply, f64)>,
}

struct Shared {
    session: Arc<Session>,
    queue: SyncSender<Job>,
    capacity: usize,
    orientation: Orientation,
    metadata: Vec<u8>,
}

fn inference_thread(session: Arc<Session>, jobs: Arc<Mutex<Receiver<Job>>>) {
    loop {
        let job = match jobs.lock() {
            Ok(rx) => match rx.recv() {
                Ok(j) => j,
                Err(_) => return,
            },
            Err(_) => return,
        };
        let queue_ms = job.queued.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        let out = session.predict(&job.obs, &job.prompt).map_err(|e| e.to_string());
        // A client that left meanwhile drops its receiver; nothing to answer then.
        let _ = job.reply.send((out.map(|a| (a, t.elapsed().as_secs_f64() * 1e3)), queue_ms));
    }
}

impl Shared {
    /// The answer to one binary request: a msgpack response, or the text of an error.
    async fn answer(&self, bytes: &[u8]) -> std::result::Result<Vec<u8>, String> {
        let v = protocol::unpack(bytes)?;
        let (obs, prompt) =
            protocol::observation(&v, self.session.loaded().policy.config().use_wrist, self.orientation)?;
        let (tx, rx) = tokio::sync::oneshot::channel();
        match self.queue.try_send(Job { obs, prompt, queued: Instant::now(), reply: tx }) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                return Err(format!(
                    "server busy: the inference queue is full ({} waiting, vla serve --queue {}); retry later",
                    self.capacity, self.capacity
                ))
            }
            Err(TrySendError::Disconnected(_)) => return Err("the server's inference threads have stopped".into()),
        }
        let (reply, queue_ms) = rx.await.map_err(|_| "the inference thread dropped the request".to_string())?;
        let (actions, infer_ms) = reply?;
        Ok(protocol::pack(&protocol::response(&actions, infer_ms, queue_ms)))
    }
}

/// Reads an HTTP request head (up to the blank line).
async fn read_head(stream: &mut TcpStream) -> Result<String> {
    let mut buf = Vec::with_capacity(1024);
    let mut byte = [0u8; 1];
    while !buf.ends_with(b"\r\n\r\n") {
        anyhow::ensure!(buf.len() < 16 * 1024, "request head over 16 KiB");
        let n = stream.read(&mut byte).await?;
        anyhow::ensure!(n == 1, "connection closed during the request head");
        buf.push(byte[0]);
    }
    Ok(String::from_utf8_lossy(&buf).into_owned())
}

fn header<'a>(head: &'a str, name: &str) -> Option<&'a str> {
    head.lines().skip(1).find_map(|l| {
        let (k, v) = l.split_once(':')?;
        k.trim().eq_ignore_ascii_case(name).then(|| v.trim())
    })
}

async fn plain(stream: &mut TcpStream, status: &str, body: &str) -> Result<()> {
    let r = format!(
        "HTTP/1.1 {status}\r\nContent-Type: text/plain\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    stream.write_all(r.as_bytes()).await?;
    Ok(stream.shutdown().await?)
}

/// The HTTP side: `/healthz`, or the websocket upgrade (RFC 6455's accept key).
async fn handshake(mut stream: TcpStream) -> Result<Option<WebSocketStream<TcpStream>>> {
    let head = read_head(&mut stream).await?;
    let path = head.split_whitespace().nth(1).unwrap_or("");
    if path == "/healthz" {
        plain(&mut stream, "200 OK", "OK\n").await?;
        return Ok(None);
    }
    let key = match (header(&head, "upgrade"), header(&head, "sec-websocket-key")) {
        (Some(u), Some(k)) if u.eq_ignore_ascii_case("websocket") => k.to_string(),
        _ => {
            plain(
                &mut stream,
                "400 Bad Request",
                "this is a websocket policy server (openpi protocol); GET /healthz for its health\n",
            )
            .await?;
            return Ok(None);
        }
    };
    let accept = tokio_tungstenite::tungstenite::handshake::derive_accept_key(key.as_bytes());
    let r = format!("HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Accept: {accept}\r\n\r\n");
    stream.write_all(r.as_bytes()).await?;
    Ok(Some(WebSocketStream::from_raw_socket(stream, Role::Server, None).await))
}

async fn client(stream: TcpStream, peer: SocketAddr, shared: Arc<Shared>) -> Result<()> {
    let Some(ws) = handshake(stream).await? else { return Ok(()) };
    tracing::info!("client {peer} connected");
    let (mut tx, mut rx) = ws.split();
    tx.send(Message::Binary(shared.metadata.clone().into())).await?;
    let mut served = 0usize;
    while let Some(msg) = rx.next().await {
        let reply = match msg? {
            Message::Binary(b) => match shared.answer(&b).await {
                Ok(bytes) => {
                    served += 1;
                    Message::Binary(bytes.into())
                }
                Err(e) => {
                    tracing::warn!("client {peer}: {e}");
                    Message::text(e)
                }
            },
            Message::Text(_) => Message::text("requests are binary msgpack-numpy maps (openpi_client.msgpack_numpy)"),
            Message::Close(_) => break,
            _ => continue,
        };
        tx.send(reply).await?;
    }
    tracing::info!("client {peer} left after {served} requests");
    Ok(())
}

/// Serves `session` until the process is stopped. `on_ready` gets the bound address once the
/// server accepts connections (the CLI prints it; with port 0 the OS picks one).
pub fn serve(session: Session, settings: &Settings, on_ready: impl FnOnce(SocketAddr)) -> Result<()> {
    anyhow::ensure!(settings.queue > 0 && settings.workers > 0, "--queue and --workers must be at least 1");
    let session = Arc::new(session);
    let (queue, jobs) = sync_channel::<Job>(settings.queue);
    let jobs = Arc::new(Mutex::new(jobs));
    for i in 0..settings.workers {
        let (s, j) = (session.clone(), jobs.clone());
        std::thread::Builder::new().name(format!("infer-{i}")).spawn(move || inference_thread(s, j))?;
    }
    let metadata = protocol::pack(&protocol::from_json(&session.metadata()));
    let shared =
        Arc::new(Shared { session, queue, capacity: settings.queue, orientation: settings.orientation, metadata });
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(async move {
        let listener = TcpListener::bind(settings.addr).await.with_context(|| format!("binding {}", settings.addr))?;
        on_ready(listener.local_addr()?);
        loop {
            let (stream, peer) = listener.accept().await?;
            let s = shared.clone();
            tokio::spawn(async move {
                if let Err(e) = client(stream, peer, s).await {
                    tracing::info!("client {peer}: {e:#}");
                }
            });
        }
    })
}
