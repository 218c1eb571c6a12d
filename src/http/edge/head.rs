//! Request heads: each held back until it is complete, checked with `httparse`, and answered here
//! with a problem when hyper would refuse it or its declared body is over the route's limit.

use std::io;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::task::{Context, Poll, ready};
use std::time::Duration;

use axum::http::StatusCode;
use tokio::io::{AsyncRead, AsyncReadExt as _, AsyncWrite, AsyncWriteExt as _, ReadBuf};
use tokio::net::TcpStream;

use super::connections::{ConnState, PHASE_PARTIAL_HEAD, PHASE_REQUEST};
use crate::http::problem::{Problem, types};

/// Longest request line read, bytes (method, target and version): a longer one is answered 414.
pub const MAX_REQUEST_LINE: usize = 16 * 1024;
/// Largest request head read, bytes (request line and headers): a larger one is answered 431.
pub const MAX_HEAD: usize = 64 * 1024;
/// Most headers one request may carry (hyper's own default): more are answered 431.
pub const MAX_HEADERS: usize = 100;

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
pub(super) async fn write_and_close(mut stream: TcpStream, answer: Vec<u8>) {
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
pub(super) fn find_head_end(pending: &[u8], from: usize, lead: usize) -> Option<usize> {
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
pub(super) fn problem_bytes(problem: &Problem) -> Vec<u8> {
    let body = serde_json::to_vec(problem).unwrap_or_default();
    let mut head = format!(
        "HTTP/1.1 {} {}\r\ncontent-type: {}\r\ncontent-length: {}\r\nconnection: close\r\n",
        problem.status.as_u16(),
        problem.status.canonical_reason().unwrap_or(""),
        crate::http::problem::PROBLEM_JSON,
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
}
