//! The connection edge, before hyper: request heads checked as they arrive, a cap on open
//! connections below the descriptor limit, and caps on event streams.
//!
//! - **Request heads.** Every connection is read through an [`EdgeIo`], which holds back each
//!   request head until it is complete and checks it with `httparse` (the parser hyper itself uses,
//!   so both agree on what a head is). A head that hyper would refuse with an empty body, or that
//!   declares a body over the route's limit, is answered here with a problem+json body and the
//!   connection is closed: 414 for a request line over [`MAX_REQUEST_LINE`] bytes, 431 for a head
//!   over [`MAX_HEAD`] bytes or with more than [`MAX_HEADERS`] headers, 400 for a bad, negative or
//!   repeated `Content-Length`, `Transfer-Encoding` together with `Content-Length` (RFC 9112
//!   §6.3), any version but HTTP/1.0 and HTTP/1.1 (`HTTP/0.9`, `HTTP/2.0`), an HTTP/1.1 request
//!   without `Host` or any with two (RFC 9112 §3.2), 501 for a transfer coding other than
//!   `chunked` (`gzip, chunked`; RFC 9112 §6.1), 413 at once for a declared `Content-Length` over
//!   the limit. The bodies of the requests it lets through are
//!   counted (`Content-Length`), so every head of a keep-alive connection is checked; after a
//!   chunked body the connection is closed once answered.
//! - **Connections.** [`connection_cap`] puts the cap below the open-file limit with a reserve (for
//!   snapshot and job files, the listener, the runtime). At the cap, a connection that is idle or
//!   still sending its head is closed to make room (slow clients cannot starve others); if every
//!   connection is busy, a few more are answered by [`answer_overflow`]: `/healthz` 200, anything
//!   else 503 with `Retry-After`.
//! - **Event streams.** [`StreamCaps`] counts open `GET /jobs/{id}/events` streams in all and per
//!   job; beyond either cap the answer is 503 with `Retry-After`.

use std::collections::{BTreeMap, HashMap};
use std::io;
use std::pin::Pin;
use std::sync::atomic::{AtomicU8, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll, ready};
use std::time::Duration;

use axum::http::{HeaderValue, StatusCode, header};
use tokio::io::{AsyncRead, AsyncReadExt as _, AsyncWrite, AsyncWriteExt as _, ReadBuf};
use tokio::net::TcpStream;
use tokio_util::sync::CancellationToken;

use super::problem::{Problem, types};

/// Longest request line read, bytes (method, target and version): a longer one is answered 414.
pub const MAX_REQUEST_LINE: usize = 16 * 1024;
/// Largest request head read, bytes (request line and headers): a larger one is answered 431.
pub const MAX_HEAD: usize = 64 * 1024;
/// Most headers one request may carry (hyper's own default): more are answered 431.
pub const MAX_HEADERS: usize = 100;
/// Seconds a client refused for load is told to wait.
pub const OVERLOAD_RETRY_AFTER_SECS: u32 = 1;

/// Body limits by route, for the early 413.
#[derive(Debug, Clone, Copy)]
pub struct BodyLimits {
    /// JSON routes.
    pub body: u64,
    /// `POST /snapshots`.
    pub upload: u64,
}

impl BodyLimits {
    fn for_route(self, method: &str, path: &str) -> u64 {
        let path = path.split('?').next().unwrap_or(path);
        if method == "POST" && path == "/snapshots" {
            self.upload
        } else {
            self.body
        }
    }
}

/// What a connection is doing, for choosing one to close at the cap.
#[derive(Debug, Default)]
pub struct ConnState {
    /// 0: no head byte since the last request (idle or new); 1: part of a head received;
    /// 2: a head was handed to hyper.
    phase: AtomicU8,
    /// Requests in flight and event streams open on this connection.
    busy: AtomicUsize,
    /// Requests answered (their response produced).
    answered: AtomicUsize,
    /// The reader waiting for every request before a refused head to be answered.
    waiting: Mutex<Option<std::task::Waker>>,
}

const PHASE_IDLE: u8 = 0;
const PHASE_PARTIAL_HEAD: u8 = 1;
const PHASE_REQUEST: u8 = 2;

impl ConnState {
    /// Marks the connection busy until the guard is dropped (a request being answered, an event
    /// stream being sent).
    pub fn busy(self: &Arc<Self>) -> BusyGuard {
        self.busy.fetch_add(1, Ordering::SeqCst);
        BusyGuard(Arc::clone(self))
    }

    /// Whether closing it loses no request: nothing in flight and no head complete.
    fn evictable(&self) -> bool {
        self.busy.load(Ordering::SeqCst) == 0 && self.phase.load(Ordering::SeqCst) != PHASE_REQUEST
    }
}

impl ConnState {
    /// Marks a request in flight until the guard is dropped, when it counts as answered.
    pub fn request(self: &Arc<Self>) -> RequestGuard {
        RequestGuard {
            _busy: self.busy(),
            state: Arc::clone(self),
        }
    }
}

/// See [`ConnState::request`].
#[derive(Debug)]
pub struct RequestGuard {
    _busy: BusyGuard,
    state: Arc<ConnState>,
}

impl Drop for RequestGuard {
    fn drop(&mut self) {
        self.state.answered.fetch_add(1, Ordering::SeqCst);
        if let Some(waker) = self
            .state
            .waiting
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take()
        {
            waker.wake();
        }
    }
}

/// See [`ConnState::busy`].
#[derive(Debug)]
pub struct BusyGuard(Arc<ConnState>);

impl Drop for BusyGuard {
    fn drop(&mut self) {
        if self.0.busy.fetch_sub(1, Ordering::SeqCst) == 1 {
            // answered: until the next head byte the connection is idle
            let _ = self.0.phase.compare_exchange(
                PHASE_REQUEST,
                PHASE_IDLE,
                Ordering::SeqCst,
                Ordering::SeqCst,
            );
        }
    }
}

/// The open connections, for the cap. A connection counts until its task has ended and its
/// descriptor is closed, also after it was chosen to be closed at the cap.
#[derive(Debug, Default)]
pub struct Connections {
    open: Mutex<BTreeMap<u64, (Arc<ConnState>, CancellationToken)>>,
    next: AtomicUsize,
    /// Notified whenever a connection is unregistered.
    closed: tokio::sync::Notify,
}

/// A registered connection; dropping it unregisters it.
#[derive(Debug)]
pub struct Registered {
    connections: Arc<Connections>,
    id: u64,
    /// Its state.
    pub state: Arc<ConnState>,
    /// Cancelled when it is chosen to be closed at the cap.
    pub evict: CancellationToken,
}

impl Drop for Registered {
    fn drop(&mut self) {
        self.connections.lock().remove(&self.id);
        self.connections.closed.notify_waiters();
    }
}

impl Connections {
    fn lock(
        &self,
    ) -> std::sync::MutexGuard<'_, BTreeMap<u64, (Arc<ConnState>, CancellationToken)>> {
        self.open.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Number of open connections.
    pub fn len(&self) -> usize {
        self.lock().len()
    }

    /// Whether none is open.
    pub fn is_empty(&self) -> bool {
        self.lock().is_empty()
    }

    /// Registers a new connection.
    pub fn register(self: &Arc<Self>) -> Registered {
        let id = self.next.fetch_add(1, Ordering::Relaxed) as u64;
        let state = Arc::new(ConnState::default());
        let evict = CancellationToken::new();
        self.lock().insert(id, (Arc::clone(&state), evict.clone()));
        Registered {
            connections: Arc::clone(self),
            id,
            state,
            evict,
        }
    }

    /// Asks the oldest connection that is idle or still sending its head to close; returns
    /// whether one was found. It still counts until its task has dropped it (its descriptor is
    /// still open until then): [`Connections::wait_below`] waits for that.
    pub fn evict_one(&self) -> bool {
        let open = self.lock();
        let victim = open
            .values()
            .find(|(state, evict)| !evict.is_cancelled() && state.evictable());
        match victim {
            Some((_, evict)) => {
                evict.cancel();
                true
            }
            None => false,
        }
    }

    /// Waits until fewer than `cap` connections are open, or `deadline` has passed. The accept
    /// loop waits here after choosing a connection to close, so that new connections do not
    /// outrun the closing of old ones: without it, on a loaded machine, a burst of accepts at the
    /// cap held the descriptors of every connection chosen but not yet closed, and ran out of
    /// them.
    pub async fn wait_below(&self, cap: usize, deadline: Duration) {
        let _ = tokio::time::timeout(deadline, async {
            loop {
                // created before the check, so an unregistration between them is not missed
                let closed = self.closed.notified();
                if self.len() < cap {
                    return;
                }
                closed.await;
            }
        })
        .await;
    }
}

/// Raises the soft open-file limit (`RLIMIT_NOFILE`) to the hard limit, so the connection cap can
/// be as high as the operator allows. Returns the limits before and after.
///
/// # Errors
/// The operating system's refusal (the soft limit is then unchanged).
pub fn raise_open_file_limit() -> io::Result<(Option<u64>, Option<u64>)> {
    use rustix::process::{Resource, getrlimit, setrlimit};
    let limit = getrlimit(Resource::Nofile);
    if limit.current == limit.maximum {
        return Ok((limit.current, limit.current));
    }
    let before = limit.current;
    setrlimit(
        Resource::Nofile,
        rustix::process::Rlimit {
            current: limit.maximum,
            maximum: limit.maximum,
        },
    )?;
    Ok((before, getrlimit(Resource::Nofile).current))
}

/// The connection cap and the number of overflow connections answered beyond it, from the soft
/// open-file limit less a reserve of a third (at least 96 descriptors: the overflow answers, the
/// snapshot and job files, the runtime's own descriptors; a quarter with 64 was seen to run out
/// under a flood at 256), and `configured`
/// (`--max-connections`, 0 for no further bound).
pub fn connection_cap(configured: usize) -> (usize, usize) {
    let soft = rustix::process::getrlimit(rustix::process::Resource::Nofile)
        .current
        .unwrap_or(u64::MAX)
        .min(usize::MAX as u64) as usize;
    let reserve = (soft / 3).max(96);
    let by_limit = if soft > 2 * reserve {
        soft - reserve
    } else {
        soft / 2
    };
    let cap = match configured {
        0 => by_limit,
        n => n.min(by_limit),
    }
    .max(1);
    let overflow = (reserve / 4).clamp(1, 256);
    (cap, overflow)
}

/// How the bytes after a checked head are framed.
enum Framing {
    /// `n` body bytes (0 when none is declared).
    Length(u64),
    /// A chunked body: the rest of the connection is passed through, and it is closed once
    /// answered.
    Chunked,
}

/// The connection's reader: holds back each request head until it is complete and checked (see
/// the module docs), counts the body bytes after it, and hands the rest to hyper unchanged. A
/// refused head ends the input for hyper; when hyper lets go of the connection, the problem is
/// written and the connection closed.
pub struct EdgeIo {
    inner: Option<TcpStream>,
    /// Bytes received and not yet handed to hyper, from `start`.
    buf: Vec<u8>,
    start: usize,
    /// Bytes at the front of `buf[start..]` that are checked and may be handed to hyper.
    cleared: usize,
    /// Body bytes still to come after the last checked head.
    body_left: u64,
    /// Everything is passed through (after a chunked body's head).
    passthrough: bool,
    /// Where the search for the end of the pending head resumes.
    scanned: usize,
    /// The answer to a refused head, written once hyper lets go.
    refused: Option<Vec<u8>>,
    /// Heads handed to hyper.
    heads: usize,
    limits: BodyLimits,
    state: Arc<ConnState>,
}

impl EdgeIo {
    /// Wraps an accepted connection.
    pub fn new(stream: TcpStream, limits: BodyLimits, state: Arc<ConnState>) -> Self {
        Self {
            inner: Some(stream),
            buf: Vec::new(),
            start: 0,
            cleared: 0,
            body_left: 0,
            passthrough: false,
            scanned: 0,
            refused: None,
            heads: 0,
            limits,
            state,
        }
    }

    fn pending(&self) -> &[u8] {
        &self.buf[self.start + self.cleared..]
    }

    /// Clears what can be handed to hyper: body bytes, then checked heads, until a head is
    /// incomplete or refused.
    fn advance(&mut self) {
        loop {
            let pending = self.pending().len();
            if pending == 0 || self.refused.is_some() {
                return;
            }
            if self.passthrough {
                self.cleared += pending;
                return;
            }
            if self.body_left > 0 {
                let take = self.body_left.min(pending as u64);
                self.cleared += take as usize;
                self.body_left -= take;
                continue;
            }
            self.state.phase.store(PHASE_PARTIAL_HEAD, Ordering::SeqCst);
            let at = self.start + self.cleared;
            match check_head(&self.buf[at..], &mut self.scanned, self.limits) {
                Ok(None) => return,
                Ok(Some((len, framing))) => {
                    self.scanned = 0;
                    self.cleared += len;
                    self.heads += 1;
                    self.state.phase.store(PHASE_REQUEST, Ordering::SeqCst);
                    match framing {
                        Framing::Length(n) => self.body_left = n,
                        Framing::Chunked => self.passthrough = true,
                    }
                }
                Err(problem) => {
                    tracing::debug!(status = problem.status.as_u16(), detail = %problem.detail, "request head refused");
                    self.refused = Some(problem_bytes(&problem));
                    return;
                }
            }
        }
    }
}

impl AsyncRead for EdgeIo {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        out: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = &mut *self;
        loop {
            if this.cleared > 0 {
                let n = this.cleared.min(out.remaining());
                out.put_slice(&this.buf[this.start..this.start + n]);
                this.start += n;
                this.cleared -= n;
                if this.start == this.buf.len() {
                    this.buf.clear();
                    this.start = 0;
                } else if this.start > 64 * 1024 && this.start * 2 > this.buf.len() {
                    this.buf.drain(..this.start);
                    this.start = 0;
                }
                return Poll::Ready(Ok(()));
            }
            if this.refused.is_some() {
                // the end of input for hyper, once every request before the refused head is
                // answered (pipelined ones may still sit in hyper's buffer); then it lets go
                if this.state.answered.load(Ordering::SeqCst) < this.heads {
                    *this.state.waiting.lock().unwrap_or_else(|e| e.into_inner()) =
                        Some(cx.waker().clone());
                    if this.state.answered.load(Ordering::SeqCst) < this.heads {
                        return Poll::Pending;
                    }
                }
                return Poll::Ready(Ok(()));
            }
            // body bytes straight into hyper's buffer when that cannot run past the body
            let direct = this.pending().is_empty()
                && (this.passthrough || (this.body_left >= out.remaining() as u64));
            let Some(inner) = this.inner.as_mut() else {
                return Poll::Ready(Ok(()));
            };
            if direct {
                let before = out.filled().len();
                ready!(Pin::new(inner).poll_read(cx, out))?;
                let n = (out.filled().len() - before) as u64;
                if !this.passthrough {
                    this.body_left -= n;
                }
                return Poll::Ready(Ok(()));
            }
            let mut space = [0u8; 16 * 1024];
            let mut chunk = ReadBuf::new(&mut space);
            ready!(Pin::new(inner).poll_read(cx, &mut chunk))?;
            if chunk.filled().is_empty() {
                // the client closed; a partial head is dropped (hyper would only log it)
                return Poll::Ready(Ok(()));
            }
            if this.start > 0 && this.start == this.buf.len() {
                this.buf.clear();
                this.start = 0;
            }
            this.buf.extend_from_slice(chunk.filled());
            this.advance();
        }
    }
}

impl AsyncWrite for EdgeIo {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        data: &[u8],
    ) -> Poll<io::Result<usize>> {
        match self.inner.as_mut() {
            Some(inner) => Pin::new(inner).poll_write(cx, data),
            None => Poll::Ready(Err(io::ErrorKind::NotConnected.into())),
        }
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        match self.inner.as_mut() {
            Some(inner) => Pin::new(inner).poll_write_vectored(cx, bufs),
            None => Poll::Ready(Err(io::ErrorKind::NotConnected.into())),
        }
    }

    fn is_write_vectored(&self) -> bool {
        true
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        match self.inner.as_mut() {
            Some(inner) => Pin::new(inner).poll_flush(cx),
            None => Poll::Ready(Ok(())),
        }
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        if self.refused.is_some() {
            // the problem still has to be written (on drop)
            return Poll::Ready(Ok(()));
        }
        match self.inner.as_mut() {
            Some(inner) => Pin::new(inner).poll_shutdown(cx),
            None => Poll::Ready(Ok(())),
        }
    }
}

impl Drop for EdgeIo {
    fn drop(&mut self) {
        let (Some(answer), Some(stream)) = (self.refused.take(), self.inner.take()) else {
            return;
        };
        if let Ok(runtime) = tokio::runtime::Handle::try_current() {
            runtime.spawn(write_and_close(stream, answer));
        }
    }
}

/// Writes `answer`, ends the sending side, and reads (and drops) what the client still sends for
/// a bounded time, so that closing does not reset the connection before the client has read the
/// answer.
async fn write_and_close(mut stream: TcpStream, answer: Vec<u8>) {
    let _ = tokio::time::timeout(Duration::from_secs(5), async {
        stream.write_all(&answer).await?;
        stream.shutdown().await?;
        let mut sink = vec![0u8; 16 * 1024];
        let mut drained = 0usize;
        while drained < 8 << 20 {
            let n = stream.read(&mut sink).await?;
            if n == 0 {
                break;
            }
            drained += n;
        }
        io::Result::Ok(())
    })
    .await;
}

/// Checks the head at the front of `pending` (see the module docs): `Ok(None)` while it is
/// incomplete and within the limits, `Ok(Some((length, framing)))` when it is complete and
/// acceptable, the problem otherwise. `scanned` is where the search for its end resumes.
#[allow(
    clippy::result_large_err,
    reason = "the Problem is the HTTP answer itself, built once per refusal"
)]
fn check_head(
    pending: &[u8],
    scanned: &mut usize,
    limits: BodyLimits,
) -> Result<Option<(usize, Framing)>, Problem> {
    // empty lines before a request line are allowed (RFC 9112 §2.2), and are part of the head
    let lead = pending
        .iter()
        .position(|&b| b != b'\r' && b != b'\n')
        .unwrap_or(pending.len());
    let from = (*scanned).max(lead);
    let end = find_head_end(pending, from, lead);
    let line_end = pending[lead..].iter().position(|&b| b == b'\n');
    let line_len = line_end.unwrap_or(pending.len() - lead);
    if line_len > MAX_REQUEST_LINE {
        return Err(uri_too_long());
    }
    let Some(end) = end else {
        *scanned = pending.len();
        if pending.len() > MAX_HEAD {
            return Err(headers_too_large(format!(
                "the request head is larger than {MAX_HEAD} bytes; send fewer or shorter headers"
            )));
        }
        return Ok(None);
    };
    if end > MAX_HEAD {
        return Err(headers_too_large(format!(
            "the request head is larger than {MAX_HEAD} bytes; send fewer or shorter headers"
        )));
    }
    let mut headers = [httparse::EMPTY_HEADER; MAX_HEADERS];
    let mut request = httparse::Request::new(&mut headers);
    let parsed = request.parse(&pending[..end]);
    let len = match parsed {
        Ok(httparse::Status::Complete(len)) => len,
        Ok(httparse::Status::Partial) => {
            return Err(malformed(
                "the request head ends before its header section is complete",
            ));
        }
        Err(httparse::Error::TooManyHeaders) => {
            return Err(headers_too_large(format!(
                "the request has more than {MAX_HEADERS} headers; send fewer"
            )));
        }
        Err(httparse::Error::Version) => {
            return Err(malformed(
                "the request line must end in HTTP/1.1 (or HTTP/1.0); other versions, HTTP/0.9 \
                 and HTTP/2.0 included, are not served on this port",
            ));
        }
        Err(e) => {
            return Err(malformed(format!(
                "the request head is not valid HTTP/1.1: {e}"
            )));
        }
    };
    let method = request.method.unwrap_or("");
    let target = request.path.unwrap_or("");
    if axum::http::Uri::try_from(target).is_err() {
        return Err(malformed(format!(
            "the request target is not a valid URI path (`{}`)",
            target.chars().take(64).collect::<String>()
        )));
    }
    let mut content_length: Option<u64> = None;
    // the transfer codings of every Transfer-Encoding line, in order (RFC 9112 §6.1)
    let mut codings: Option<Vec<String>> = None;
    let mut hosts = 0usize;
    for h in request.headers.iter() {
        if h.name.eq_ignore_ascii_case("host") {
            hosts += 1;
            continue;
        }
        if h.name.eq_ignore_ascii_case("content-length") {
            if content_length.is_some() {
                return Err(malformed(
                    "the request carries Content-Length more than once; send it exactly once",
                ));
            }
            let text = std::str::from_utf8(h.value).unwrap_or("").trim();
            let valid = !text.is_empty() && text.bytes().all(|b| b.is_ascii_digit());
            let value = valid.then(|| text.parse::<u64>().ok()).flatten();
            match value {
                Some(n) => content_length = Some(n),
                None => {
                    return Err(malformed(format!(
                        "Content-Length must be a non-negative whole number of bytes, got `{}`",
                        String::from_utf8_lossy(h.value)
                            .chars()
                            .take(40)
                            .collect::<String>()
                    )));
                }
            }
        } else if h.name.eq_ignore_ascii_case("transfer-encoding") {
            let text = String::from_utf8_lossy(h.value);
            let list = codings.get_or_insert_with(Vec::new);
            list.extend(
                text.split(',')
                    .map(|c| c.trim().to_ascii_lowercase())
                    .filter(|c| !c.is_empty()),
            );
        }
    }
    // RFC 9112 §3.2: a Host in every HTTP/1.1 request, and never two
    if hosts > 1 {
        return Err(malformed(
            "the request carries Host more than once (RFC 9112 §3.2); send exactly one",
        ));
    }
    if hosts == 0 && request.version == Some(1) {
        return Err(malformed(
            "an HTTP/1.1 request must carry a Host header (RFC 9112 §3.2); send one",
        ));
    }
    if let Some(codings) = codings {
        if content_length.is_some() {
            return Err(malformed(
                "the request carries both Transfer-Encoding and Content-Length (RFC 9112 §6.3); \
                 send one of them",
            ));
        }
        if request.version == Some(0) {
            return Err(malformed(
                "Transfer-Encoding is not allowed in an HTTP/1.0 request",
            ));
        }
        // RFC 9112 §6.1: a coding the server does not understand is answered 501; this one
        // decodes `chunked` only (a gzip or deflate coding would reach the handler still encoded)
        if let Some(other) = codings.iter().find(|c| c.as_str() != "chunked") {
            return Err(Problem::new(
                types::NOT_IMPLEMENTED,
                "Not implemented",
                StatusCode::NOT_IMPLEMENTED,
                format!(
                    "the transfer coding `{}` is not one this service decodes (RFC 9112 §6.1); \
                     send the body with Content-Length, or with `Transfer-Encoding: chunked` \
                     alone",
                    other.chars().take(40).collect::<String>()
                ),
            ));
        }
        if codings.len() != 1 {
            return Err(malformed(
                "Transfer-Encoding must name `chunked` exactly once (RFC 9112 §6.1)",
            ));
        }
        return Ok(Some((len, Framing::Chunked)));
    }
    let declared = content_length.unwrap_or(0);
    let limit = limits.for_route(method, target);
    if declared > limit {
        return Err(Problem::new(
            types::BODY_TOO_LARGE,
            "Body too large",
            StatusCode::PAYLOAD_TOO_LARGE,
            format!(
                "the declared Content-Length of {declared} bytes is over this route's limit of \
                 {limit} bytes; send a smaller body"
            ),
        )
        .with_extension("limit_bytes", serde_json::json!(limit)));
    }
    Ok(Some((len, Framing::Length(declared))))
}

/// The index just after the empty line that ends the head starting at `lead`, searching from
/// `from`.
fn find_head_end(pending: &[u8], from: usize, lead: usize) -> Option<usize> {
    let mut i = from.saturating_sub(3).max(lead);
    while i < pending.len() {
        if pending[i] == b'\n' {
            if pending.get(i + 1) == Some(&b'\n') {
                return Some(i + 2);
            }
            if pending.get(i + 1) == Some(&b'\r') && pending.get(i + 2) == Some(&b'\n') {
                return Some(i + 3);
            }
        }
        i += 1;
    }
    None
}

fn malformed(detail: impl Into<String>) -> Problem {
    Problem::new(
        types::MALFORMED_REQUEST,
        "Malformed request",
        StatusCode::BAD_REQUEST,
        detail,
    )
}

fn uri_too_long() -> Problem {
    Problem::new(
        types::URI_TOO_LONG,
        "URI too long",
        StatusCode::URI_TOO_LONG,
        format!(
            "the request line is longer than {MAX_REQUEST_LINE} bytes; ids and paths are short, \
             send a shorter one"
        ),
    )
    .with_extension("limit_bytes", serde_json::json!(MAX_REQUEST_LINE))
}

fn headers_too_large(detail: String) -> Problem {
    Problem::new(
        types::HEADERS_TOO_LARGE,
        "Request header fields too large",
        StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
        detail,
    )
    .with_extension("limit_bytes", serde_json::json!(MAX_HEAD))
    .with_extension("max_headers", serde_json::json!(MAX_HEADERS))
}

/// A whole HTTP/1.1 response carrying `problem`, closing the connection.
fn problem_bytes(problem: &Problem) -> Vec<u8> {
    let body = serde_json::to_vec(problem).unwrap_or_default();
    let mut head = format!(
        "HTTP/1.1 {} {}\r\ncontent-type: {}\r\ncontent-length: {}\r\nconnection: close\r\n",
        problem.status.as_u16(),
        problem.status.canonical_reason().unwrap_or(""),
        super::problem::PROBLEM_JSON,
        body.len()
    );
    for (name, value) in &problem.headers {
        if let Ok(value) = value.to_str() {
            head.push_str(&format!("{name}: {value}\r\n"));
        }
    }
    head.push_str("\r\n");
    let mut bytes = head.into_bytes();
    bytes.extend_from_slice(&body);
    bytes
}

fn overloaded(detail: impl Into<String>) -> Problem {
    Problem::new(
        types::OVERLOADED,
        "Overloaded",
        StatusCode::SERVICE_UNAVAILABLE,
        detail,
    )
    .with_header(
        header::RETRY_AFTER,
        HeaderValue::from(OVERLOAD_RETRY_AFTER_SECS),
    )
}

/// Answers a connection accepted beyond the cap while every connection is busy: reads its head
/// (for at most a second), answers `GET /healthz` 200 as the route does and anything else 503
/// with `Retry-After`, and closes.
pub async fn answer_overflow(mut stream: TcpStream) {
    let mut head = Vec::with_capacity(1024);
    let read = tokio::time::timeout(Duration::from_secs(1), async {
        let mut chunk = [0u8; 4096];
        while head.len() < MAX_HEAD {
            let n = stream.read(&mut chunk).await?;
            if n == 0 {
                break;
            }
            head.extend_from_slice(&chunk[..n]);
            if find_head_end(&head, 0, 0).is_some() {
                break;
            }
        }
        io::Result::Ok(())
    })
    .await;
    if !matches!(read, Ok(Ok(()))) {
        return;
    }
    let mut headers = [httparse::EMPTY_HEADER; MAX_HEADERS];
    let mut request = httparse::Request::new(&mut headers);
    let health = matches!(request.parse(&head), Ok(httparse::Status::Complete(_)))
        && matches!(request.method, Some("GET" | "HEAD"))
        && request.path == Some("/healthz");
    let answer = if health {
        let body = br#"{"status":"ok"}"#;
        let mut bytes = format!(
            "HTTP/1.1 200 OK\r\ncontent-type: application/json\r\ncontent-length: {}\r\n\
             connection: close\r\n\r\n",
            body.len()
        )
        .into_bytes();
        if request.method == Some("GET") {
            bytes.extend_from_slice(body);
        }
        bytes
    } else {
        problem_bytes(&overloaded(
            "every connection the service can hold is busy; retry after the Retry-After seconds",
        ))
    };
    write_and_close(stream, answer).await;
}

/// Open event streams, in all and per job.
#[derive(Debug)]
pub struct StreamCaps {
    total: usize,
    per_job: usize,
    open: Mutex<(usize, HashMap<String, usize>)>,
}

/// An admitted event stream; dropping it frees its place.
#[derive(Debug)]
pub struct StreamPermit {
    caps: Arc<StreamCaps>,
    job: String,
}

impl StreamCaps {
    /// Caps of `total` streams and `per_job` on one job.
    pub fn new(total: usize, per_job: usize) -> Self {
        Self {
            total,
            per_job,
            open: Mutex::new((0, HashMap::new())),
        }
    }

    /// Admits one more stream on `job`.
    ///
    /// # Errors
    /// A 503 problem with `Retry-After` naming the cap that is reached.
    #[allow(
        clippy::result_large_err,
        reason = "the Problem is the HTTP answer itself, built once per refusal"
    )]
    pub fn admit(self: &Arc<Self>, job: &str) -> Result<StreamPermit, Problem> {
        let mut open = self.open.lock().unwrap_or_else(|e| e.into_inner());
        if open.0 >= self.total {
            return Err(overloaded(format!(
                "{} event streams are open, the most this service holds \
                 (--max-event-streams); poll GET /jobs/{{id}} or retry later",
                self.total
            ))
            .with_extension("max_event_streams", serde_json::json!(self.total)));
        }
        let on_job = open.1.get(job).copied().unwrap_or(0);
        if on_job >= self.per_job {
            return Err(overloaded(format!(
                "{} event streams are open on this job, the most one job may have \
                 (--max-event-streams-per-job); poll GET /jobs/{{id}} or retry later",
                self.per_job
            ))
            .with_extension("max_event_streams_per_job", serde_json::json!(self.per_job)));
        }
        open.0 += 1;
        *open.1.entry(job.to_owned()).or_insert(0) += 1;
        Ok(StreamPermit {
            caps: Arc::clone(self),
            job: job.to_owned(),
        })
    }

    /// Streams open now.
    pub fn open(&self) -> usize {
        self.open.lock().unwrap_or_else(|e| e.into_inner()).0
    }
}

impl Drop for StreamPermit {
    fn drop(&mut self) {
        let mut open = self.caps.open.lock().unwrap_or_else(|e| e.into_inner());
        open.0 = open.0.saturating_sub(1);
        if let Some(n) = open.1.get_mut(&self.job) {
            *n -= 1;
            if *n == 0 {
                open.1.remove(&self.job);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: BodyLimits = BodyLimits {
        body: 1024,
        upload: 4096,
    };

    #[expect(
        clippy::result_large_err,
        reason = "the refusal is the problem written to the socket, as check_head returns it"
    )]
    fn check(head: &str) -> Result<Option<(usize, Framing)>, Problem> {
        let mut scanned = 0;
        check_head(head.as_bytes(), &mut scanned, LIMITS)
    }

    fn status(head: &str) -> u16 {
        match check(head) {
            Err(p) => p.status.as_u16(),
            Ok(Some(_)) => 200,
            Ok(None) => 0,
        }
    }

    #[test]
    fn heads_are_checked_as_hyper_would_but_answered_with_problems() {
        assert_eq!(status("GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n"), 200);
        assert_eq!(status("\r\nGET /healthz HTTP/1.1\r\nHost: x\r\n\r\n"), 200);
        assert_eq!(
            status("GET /healthz HTTP/1.1\r\nHost: x\r\n"),
            0,
            "incomplete"
        );
        assert_eq!(status("GET /healthz\r\n\r\n"), 400, "HTTP/0.9");
        assert_eq!(status("GET /healthz HTTP/2.0\r\n\r\n"), 400);
        assert_eq!(
            status("POST /generate HTTP/1.1\r\nHost: x\r\nContent-Length: abc\r\n\r\n"),
            400
        );
        assert_eq!(
            status("POST /generate HTTP/1.1\r\nHost: x\r\nContent-Length: -1\r\n\r\n"),
            400
        );
        assert_eq!(
            status(
                "POST /generate HTTP/1.1\r\nHost: x\r\nContent-Length: 2\r\nContent-Length: 2\r\n\r\n"
            ),
            400
        );
        assert_eq!(
            status(
                "POST /generate HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: chunked\r\nContent-Length: 2\r\n\r\n"
            ),
            400
        );
        assert_eq!(
            status("POST /generate HTTP/1.1\r\nHost: x\r\nContent-Length: 1025\r\n\r\n"),
            413
        );
        assert_eq!(
            status("POST /snapshots HTTP/1.1\r\nHost: x\r\nContent-Length: 1025\r\n\r\n"),
            200
        );
        assert_eq!(
            status("POST /snapshots HTTP/1.1\r\nHost: x\r\nContent-Length: 4097\r\n\r\n"),
            413
        );
        let long = format!(
            "GET /snapshots/{} HTTP/1.1\r\nHost: x\r\n\r\n",
            "a".repeat(MAX_REQUEST_LINE)
        );
        assert_eq!(status(&long), 414);
        assert_eq!(
            status(&"GET /".repeat(MAX_REQUEST_LINE)),
            414,
            "before the line ends"
        );
        let many: String = (0..=MAX_HEADERS).map(|i| format!("x-{i}: 1\r\n")).collect();
        assert_eq!(
            status(&format!("GET / HTTP/1.1\r\nHost: x\r\n{many}\r\n")),
            431
        );
        let big = format!(
            "GET / HTTP/1.1\r\nHost: x\r\nx: {}\r\n",
            "a".repeat(MAX_HEAD)
        );
        assert_eq!(status(&big), 431, "before the head ends");
        assert!(matches!(
            check("POST /generate HTTP/1.1\r\nHost: x\r\nContent-Length: 7\r\n\r\n"),
            Ok(Some((_, Framing::Length(7))))
        ));
        assert!(matches!(
            check("POST /generate HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: chunked\r\n\r\n"),
            Ok(Some((_, Framing::Chunked)))
        ));
    }

    #[test]
    fn host_must_appear_once_in_http_1_1_and_only_chunked_is_decoded() {
        // RFC 9112 §3.2
        assert_eq!(status("GET /healthz HTTP/1.1\r\n\r\n"), 400, "no Host");
        assert_eq!(
            status("GET /healthz HTTP/1.1\r\nHost: a\r\nhost: b\r\n\r\n"),
            400,
            "two Hosts"
        );
        assert_eq!(
            status("GET /healthz HTTP/1.0\r\nHost: a\r\nHost: a\r\n\r\n"),
            400
        );
        assert_eq!(
            status("GET /healthz HTTP/1.0\r\n\r\n"),
            200,
            "1.0 needs none"
        );
        // RFC 9112 §6.1
        let te = |value: &str| {
            status(&format!(
                "POST /generate HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: {value}\r\n\r\n"
            ))
        };
        assert_eq!(te("gzip, chunked"), 501);
        assert_eq!(te("chunked, gzip"), 501);
        assert_eq!(te("x-custom,chunked"), 501);
        assert_eq!(te("chunked, chunked"), 400);
        assert_eq!(te(""), 400);
        assert_eq!(te("Chunked"), 200);
        assert_eq!(
            status(
                "POST /generate HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: gzip\r\n\
                 Transfer-Encoding: chunked\r\n\r\n"
            ),
            501,
            "codings of two lines are one list"
        );
        let Err(refused) =
            check("POST /generate HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: gzip, chunked\r\n\r\n")
        else {
            panic!("gzip, chunked is refused");
        };
        assert_eq!(refused.status, StatusCode::NOT_IMPLEMENTED);
    }

    #[test]
    fn stream_caps_count_in_all_and_per_job_and_free_on_drop() {
        let caps = Arc::new(StreamCaps::new(3, 2));
        let a1 = caps.admit("a").unwrap();
        let _a2 = caps.admit("a").unwrap();
        let refused = caps.admit("a").unwrap_err();
        assert_eq!(refused.status, StatusCode::SERVICE_UNAVAILABLE);
        assert!(refused.detail.contains("--max-event-streams-per-job"));
        let _b1 = caps.admit("b").unwrap();
        let refused = caps.admit("c").unwrap_err();
        assert!(
            refused.detail.contains("--max-event-streams)"),
            "{}",
            refused.detail
        );
        drop(a1);
        assert_eq!(caps.open(), 2);
        caps.admit("c").expect("a place was freed");
    }

    #[test]
    fn the_oldest_idle_connection_is_evicted_never_a_busy_one() {
        let connections = Arc::new(Connections::default());
        let busy = connections.register();
        busy.state.phase.store(PHASE_REQUEST, Ordering::SeqCst);
        let _guard = busy.state.busy();
        let idle = connections.register();
        assert_eq!(connections.len(), 2);
        assert!(connections.evict_one());
        assert!(idle.evict.is_cancelled());
        assert!(!busy.evict.is_cancelled());
        assert_eq!(connections.len(), 2, "counted until its task drops it");
        assert!(!connections.evict_one(), "only a busy one is left");
        drop(idle);
        assert_eq!(connections.len(), 1);
    }

    #[tokio::test]
    async fn the_accept_loop_waits_until_a_chosen_connection_is_closed() {
        let connections = Arc::new(Connections::default());
        let idle = connections.register();
        assert!(connections.evict_one());
        let waiter = {
            let connections = Arc::clone(&connections);
            tokio::spawn(async move {
                connections.wait_below(1, Duration::from_secs(30)).await;
                connections.len()
            })
        };
        tokio::time::sleep(Duration::from_millis(50)).await;
        assert!(!waiter.is_finished(), "the chosen connection is still open");
        drop(idle);
        let open = tokio::time::timeout(Duration::from_secs(5), waiter)
            .await
            .expect("woken when it was dropped")
            .unwrap();
        assert_eq!(open, 0);
    }
}
