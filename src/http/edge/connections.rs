//! Open connections: the cap below the open-file limit, the choice of one to close at the cap, and
//! the answer to connections beyond it.

use std::collections::BTreeMap;
use std::io;
use std::sync::atomic::{AtomicU8, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::io::AsyncReadExt as _;
use tokio::net::TcpStream;
use tokio_util::sync::CancellationToken;

use super::head::{MAX_HEAD, MAX_HEADERS, find_head_end, problem_bytes, write_and_close};
use super::overloaded;

/// What a connection is doing, for choosing one to close at the cap.
#[derive(Debug, Default)]
pub struct ConnState {
    /// 0: no head byte since the last request (idle or new); 1: part of a head received;
    /// 2: a head was handed to hyper.
    pub(super) phase: AtomicU8,
    /// Requests in flight and event streams open on this connection.
    busy: AtomicUsize,
    /// Requests answered (their response produced).
    pub(super) answered: AtomicUsize,
    /// The reader waiting for every request before a refused head to be answered.
    pub(super) waiting: Mutex<Option<std::task::Waker>>,
}

const PHASE_IDLE: u8 = 0;
pub(super) const PHASE_PARTIAL_HEAD: u8 = 1;
pub(super) const PHASE_REQUEST: u8 = 2;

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

#[cfg(test)]
mod tests {
    use super::*;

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
