//! The proxy: one listener per forwarded port (loopback only), one thread per connection that
//! polls both sockets, queues what it reads with a release time, and writes what is due.
//!
//! Times count from the [`Clock`] the caller gives (shared by every port of a run, so that a
//! fault starts at the same instant on the RTDE and the script connection, and a monitor can
//! relate its own observations to the fault's start).

use std::collections::VecDeque;
use std::io::{self, ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::Context;

use super::rtde::{CommandLimits, CommandStats, Tap};
use super::{FaultKind, FaultPlan, Rng};

/// The run's time origin, and the instant of the loop's first speedj through any proxy of the
/// run (the fault schedule's origin: a fault acts on the moving arms, whatever the setup took).
#[derive(Clone, Copy, Debug)]
pub struct Clock {
    pub t0: Instant,
    motion: &'static AtomicU64,
    /// Until when [s since the origin] the monitor saw the arms inside the core's clearance
    /// damper zone (plus a margin), as f64 bits.
    damper_until: &'static AtomicU64,
}

impl Clock {
    /// A new origin (leaks two words per run: a test tool).
    pub fn new() -> Clock {
        Clock {
            t0: Instant::now(),
            motion: Box::leak(Box::new(AtomicU64::new(f64::NAN.to_bits()))),
            damper_until: Box::leak(Box::new(AtomicU64::new(0f64.to_bits()))),
        }
    }
    /// The monitor saw the arms' true clearance inside the damper zone: until `until` [s since
    /// the origin] a command is judged as shaped by the clearance damper.
    pub fn note_damper(&self, until: f64) {
        self.damper_until.store(until.to_bits(), Ordering::Relaxed);
    }
    /// Whether now is within the last [`Clock::note_damper`].
    pub fn in_damper(&self) -> bool {
        self.secs() <= f64::from_bits(self.damper_until.load(Ordering::Relaxed))
    }
    /// Seconds since the origin.
    pub fn secs(&self) -> f64 {
        self.t0.elapsed().as_secs_f64()
    }
    /// When the first speedj passed [s since the origin], if one has.
    pub fn motion_start(&self) -> Option<f64> {
        let v = f64::from_bits(self.motion.load(Ordering::Relaxed));
        (!v.is_nan()).then_some(v)
    }
    /// Notes a speedj now (the first one sets the schedule's origin).
    pub fn note_motion(&self) {
        let _ = self.motion.compare_exchange(
            f64::NAN.to_bits(),
            self.secs().to_bits(),
            Ordering::Relaxed,
            Ordering::Relaxed,
        );
    }
    /// Seconds on the fault schedule (−∞ before the first speedj).
    pub fn schedule_secs(&self) -> f64 {
        self.motion_start()
            .map_or(f64::NEG_INFINITY, |m| self.secs() - m)
    }
}

impl Default for Clock {
    fn default() -> Self {
        Clock::new()
    }
}

/// What the proxy did, shared by its threads.
#[derive(Debug, Default)]
pub struct ProxyCounters {
    /// RTDE data packages from the arm, and bits flipped in them.
    pub packages: AtomicU64,
    pub flips: AtomicU64,
    /// Connections reset.
    pub resets: AtomicU64,
    pub connections: AtomicU64,
    /// Chunks read and not yet written, over all connections (a fault that holds packages:
    /// delay, stall). After the loop's stop the monitor waits until this is 0: what the link
    /// still holds reaches the arm after the loop has ended.
    pub pending: AtomicU64,
    /// The loop's speedj commands through this proxy, checked (see [`CommandLimits`]).
    pub commands: std::sync::Mutex<CommandStats>,
}

/// One forwarded port.
pub struct Forward {
    /// Where the proxy listens (what `precut run` connects to).
    pub listen: SocketAddr,
    stop: Arc<AtomicBool>,
    accept: Option<JoinHandle<()>>,
}

impl Forward {
    /// Listens on `listen` (a loopback address; port 0: the OS picks), forwards each connection
    /// to `upstream` with `plan` applied. `rtde`: the port speaks RTDE (flips apply).
    /// `priority`: SCHED_FIFO for the connection threads when permitted (the network is a
    /// machine of its own, like the emulated arms: the host's load must not add its faults).
    #[allow(clippy::too_many_arguments)]
    pub fn spawn(
        listen: SocketAddr,
        upstream: SocketAddr,
        plan: Option<FaultPlan>,
        rtde: bool,
        clock: Clock,
        counters: Arc<ProxyCounters>,
        priority: Option<i32>,
        limits: Option<CommandLimits>,
    ) -> anyhow::Result<Forward> {
        anyhow::ensure!(
            listen.ip().is_loopback() && upstream.ip().is_loopback(),
            "the fault proxy works on loopback only ({listen} → {upstream})"
        );
        let l = TcpListener::bind(listen).with_context(|| format!("binding {listen}"))?;
        l.set_nonblocking(true)?;
        let listen = l.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let st = stop.clone();
        let accept = std::thread::Builder::new()
            .name(format!("fault proxy {listen}"))
            .spawn(move || {
                let mut n = 0u64;
                while !st.load(Ordering::Relaxed) {
                    match l.accept() {
                        Ok((client, _)) => {
                            n += 1;
                            counters.connections.fetch_add(1, Ordering::Relaxed);
                            let (st2, c2) = (st.clone(), counters.clone());
                            // Each connection its own stream of faults, from the plan's seed.
                            let plan = plan.map(|p| FaultPlan {
                                seed: p.seed.wrapping_add(n),
                                ..p
                            });
                            let _ = std::thread::Builder::new()
                                .name("fault proxy conn".into())
                                .spawn(move || {
                                    if let Some(p) = priority {
                                        crate::rtsetup::fifo_current_thread(p);
                                    }
                                    if let Ok(server) = TcpStream::connect_timeout(
                                        &upstream,
                                        Duration::from_secs(2),
                                    ) {
                                        let _ = serve(
                                            client, server, plan, rtde, limits, clock, &c2, &st2,
                                        );
                                    }
                                });
                        }
                        Err(e) if e.kind() == ErrorKind::WouldBlock => {
                            std::thread::sleep(Duration::from_millis(2))
                        }
                        Err(_) => std::thread::sleep(Duration::from_millis(2)),
                    }
                }
            })?;
        Ok(Forward {
            listen,
            stop,
            accept: Some(accept),
        })
    }
}

impl Drop for Forward {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(j) = self.accept.take() {
            let _ = j.join();
        }
    }
}

/// Bytes waiting to be written, with the time they may go.
#[derive(Default)]
struct Queue {
    items: VecDeque<(f64, Vec<u8>, usize)>,
    last_release: f64,
}

impl Queue {
    fn push(&mut self, release: f64, bytes: Vec<u8>) {
        if bytes.is_empty() {
            return;
        }
        // TCP keeps the order: nothing overtakes what was read before it.
        let r = release.max(self.last_release);
        self.last_release = r;
        self.items.push_back((r, bytes, 0));
    }

    fn next_due(&self) -> Option<f64> {
        self.items.front().map(|i| i.0)
    }

    /// Writes what is due at `now` (one byte per write while `segment`). `Err` on a broken
    /// socket.
    fn flush(&mut self, to: &mut TcpStream, now: f64, segment: bool) -> io::Result<()> {
        while let Some((r, bytes, off)) = self.items.front_mut() {
            if *r > now {
                break;
            }
            while *off < bytes.len() {
                let end = if segment { *off + 1 } else { bytes.len() };
                match to.write(&bytes[*off..end]) {
                    Ok(0) => return Err(io::Error::new(ErrorKind::WriteZero, "closed")),
                    Ok(n) => *off += n,
                    Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(()),
                    Err(e) if e.kind() == ErrorKind::Interrupted => {}
                    Err(e) => return Err(e),
                }
            }
            self.items.pop_front();
        }
        Ok(())
    }
}

/// This connection's share of [`ProxyCounters::pending`] (given back when it ends).
struct Held<'a> {
    counter: &'a AtomicU64,
    n: u64,
}

impl Held<'_> {
    fn set(&mut self, n: usize) {
        let n = n as u64;
        if n > self.n {
            self.counter.fetch_add(n - self.n, Ordering::Relaxed);
        } else {
            self.counter.fetch_sub(self.n - n, Ordering::Relaxed);
        }
        self.n = n;
    }
}

impl Drop for Held<'_> {
    fn drop(&mut self) {
        self.set(0);
    }
}

/// SO_LINGER 0: the close that follows sends an RST instead of a FIN.
fn set_linger_zero(s: &TcpStream) {
    let l = libc::linger {
        l_onoff: 1,
        l_linger: 0,
    };
    // SAFETY: a valid socket descriptor and a properly sized linger struct.
    unsafe {
        libc::setsockopt(
            s.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_LINGER,
            &l as *const libc::linger as *const libc::c_void,
            std::mem::size_of::<libc::linger>() as libc::socklen_t,
        );
    }
}

/// Forwards one connection until either side closes, the fault resets it, or `stop`.
#[allow(clippy::too_many_arguments)]
fn serve(
    mut client: TcpStream,
    mut server: TcpStream,
    plan: Option<FaultPlan>,
    rtde: bool,
    limits: Option<CommandLimits>,
    clock: Clock,
    counters: &ProxyCounters,
    stop: &AtomicBool,
) -> io::Result<()> {
    let mut tap = Tap::checking(limits, clock);
    let r = pump(
        &mut client,
        &mut server,
        plan,
        rtde,
        clock,
        counters,
        stop,
        &mut tap,
    );
    if let Ok(mut c) = counters.commands.lock() {
        c.merge(&tap.commands);
    }
    r
}

#[allow(clippy::too_many_arguments)]
fn pump(
    client: &mut TcpStream,
    server: &mut TcpStream,
    plan: Option<FaultPlan>,
    rtde: bool,
    clock: Clock,
    counters: &ProxyCounters,
    stop: &AtomicBool,
    tap: &mut Tap,
) -> io::Result<()> {
    for s in [&*client, &*server] {
        s.set_nonblocking(true)?;
        s.set_nodelay(true)?;
    }
    let mut rng = Rng::new(plan.map_or(1, |p| p.seed));
    let (mut up, mut down) = (Queue::default(), Queue::default());
    let mut buf = vec![0u8; 64 * 1024];
    let mut flipped = Vec::with_capacity(64 * 1024);
    let (mut seen_packages, mut seen_flips) = (0u64, 0u64);
    let mut held = Held {
        counter: &counters.pending,
        n: 0,
    };
    while !stop.load(Ordering::Relaxed) {
        let now = clock.secs();
        let sched = clock.schedule_secs();
        let active = plan.filter(|p| p.active(sched)).map(|p| p.kind);
        let started = plan.is_some_and(|p| sched >= p.start_s);
        if started && plan.is_some_and(|p| p.kind == FaultKind::Rst) {
            set_linger_zero(client);
            set_linger_zero(server);
            counters.resets.fetch_add(1, Ordering::Relaxed);
            return Ok(());
        }
        let black_hole = started && plan.is_some_and(|p| p.kind == FaultKind::HalfOpen);
        // The release time of what is read now.
        let release = |rng: &mut Rng| match (active, plan) {
            (Some(FaultKind::Delay(d)), _) => now + d,
            (Some(FaultKind::Jitter(j)), _) => now + j * rng.unit(),
            (Some(FaultKind::Stall), Some(p)) => now + (p.start_s + p.duration_s - sched),
            _ => now,
        };
        let mut fds = [
            libc::pollfd {
                fd: client.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            },
            libc::pollfd {
                fd: server.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            },
        ];
        let due = [up.next_due(), down.next_due()]
            .into_iter()
            .flatten()
            .fold(now + 0.005, f64::min);
        let wait_ms = (((due - now) * 1e3).ceil() as i32).clamp(0, 5);
        // SAFETY: two valid pollfd entries.
        unsafe { libc::poll(fds.as_mut_ptr(), 2, wait_ms) };
        let mut eof = None;
        for (from_client, stream) in [(true, &mut *client), (false, &mut *server)] {
            loop {
                match stream.read(&mut buf) {
                    Ok(0) => {
                        eof = Some(from_client);
                        break;
                    }
                    Ok(n) => {
                        if black_hole {
                            continue;
                        }
                        let r = release(&mut rng);
                        if from_client {
                            if rtde {
                                tap.to_arm(&buf[..n]);
                            }
                            up.push(r, buf[..n].to_vec());
                        } else if rtde {
                            flipped.clear();
                            let flip = match active {
                                Some(FaultKind::Flip { field, per }) => {
                                    Some((field, per, &mut rng))
                                }
                                _ => None,
                            };
                            tap.from_arm(&buf[..n], &mut flipped, flip);
                            down.push(r, flipped.clone());
                        } else {
                            down.push(r, buf[..n].to_vec());
                        }
                    }
                    Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                    Err(e) if e.kind() == ErrorKind::Interrupted => {}
                    Err(_) => return Ok(()),
                }
            }
        }
        counters
            .packages
            .fetch_add(tap.packages - seen_packages, Ordering::Relaxed);
        counters
            .flips
            .fetch_add(tap.flips - seen_flips, Ordering::Relaxed);
        (seen_packages, seen_flips) = (tap.packages, tap.flips);
        let now = clock.secs();
        let segment =
            plan.is_some_and(|p| p.kind == FaultKind::Segment && p.active(clock.schedule_secs()));
        if up.flush(server, now, segment).is_err() || down.flush(client, now, segment).is_err() {
            return Ok(());
        }
        held.set(up.items.len() + down.items.len());
        if let Some(from_client) = eof {
            // One side closed: deliver what is queued towards the other (on schedule, bounded
            // by 5 s), then close it too.
            let (q, to) = if from_client {
                (&mut up, &mut *server)
            } else {
                (&mut down, &mut *client)
            };
            let until = clock.secs() + 5.0;
            while !q.items.is_empty() && clock.secs() < until && !stop.load(Ordering::Relaxed) {
                if q.flush(to, clock.secs(), false).is_err() {
                    break;
                }
                held.set(q.items.len());
                std::thread::sleep(Duration::from_micros(500));
            }
            let _ = to.shutdown(std::net::Shutdown::Write);
            return Ok(());
        }
    }
    Ok(())
}
