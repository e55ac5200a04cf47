//! Which rows a `bench latency` run measures: transports, pacings and the waiting strategy of
//! each side, parsed and checked before any process starts.

use rlilc_contract::config::WaitStrategy;
use std::fmt;

/// A transport under test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum Transport {
    /// iceoryx2 publish-subscribe through the contract's services, woken by its event services.
    Iceoryx2,
    /// A Unix domain socket pair (SOCK_SEQPACKET), the bytes of the same structs.
    Uds,
    /// UDP on 127.0.0.1, the bytes of the same structs.
    Udp,
    /// The physical floor: one shared cache line, both sides spinning on it.
    Shm,
}

impl Transport {
    /// Every transport, in table order.
    pub const ALL: [Transport; 4] = [Transport::Iceoryx2, Transport::Uds, Transport::Udp, Transport::Shm];

    /// The machine name (command line, CSV `transport` column).
    pub fn name(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Uds => "uds",
            Transport::Udp => "udp",
            Transport::Shm => "shm",
        }
    }

    /// The name in the human table.
    pub fn label(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Uds => "uds seqpacket",
            Transport::Udp => "udp loopback",
            Transport::Shm => "shm floor",
        }
    }

    /// The waiting modes a side of this transport can use.
    fn accepts(self, wait: WaitMode) -> bool {
        match self {
            Transport::Iceoryx2 => matches!(wait, WaitMode::Spin | WaitMode::Event | WaitMode::Hybrid),
            Transport::Uds | Transport::Udp => matches!(wait, WaitMode::Block | WaitMode::Poll),
            Transport::Shm => wait == WaitMode::Spin,
        }
    }
}

/// How the driver paces the states it publishes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum Pacing {
    /// One state per period on absolute deadlines, as the realtime plant does.
    #[value(name = "100hz")]
    Periodic,
    /// The next state as soon as the command answering the previous one arrived.
    #[value(name = "b2b")]
    BackToBack,
}

impl Pacing {
    /// Both pacings, in table order.
    pub const ALL: [Pacing; 2] = [Pacing::Periodic, Pacing::BackToBack];

    /// The name on the command line and in tables.
    pub fn name(self) -> &'static str {
        match self {
            Pacing::Periodic => "100hz",
            Pacing::BackToBack => "b2b",
        }
    }
}

/// How one side waits for the other's message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum WaitMode {
    /// iceoryx2: busy-poll the subscriber (`WaitStrategy::Spin`). Floor: spin on the cache line.
    Spin,
    /// iceoryx2: block on the event listener (`WaitStrategy::Event`).
    Event,
    /// iceoryx2: spin for the budget, then block (`WaitStrategy::Hybrid`).
    Hybrid,
    /// Socket: blocking `recv` (the natural usage).
    Block,
    /// Socket: non-blocking `recv` in a busy loop (the counterpart of spinning).
    Poll,
}

impl WaitMode {
    /// The name on the command line and in tables.
    pub fn name(self) -> &'static str {
        match self {
            WaitMode::Spin => "spin",
            WaitMode::Event => "event",
            WaitMode::Hybrid => "hybrid",
            WaitMode::Block => "block",
            WaitMode::Poll => "poll",
        }
    }

    /// The iceoryx2 strategy of this mode (`None` for the socket modes).
    pub fn strategy(self) -> Option<WaitStrategy> {
        match self {
            WaitMode::Spin => Some(WaitStrategy::Spin),
            WaitMode::Event => Some(WaitStrategy::Event),
            WaitMode::Hybrid => Some(WaitStrategy::Hybrid),
            WaitMode::Block | WaitMode::Poll => None,
        }
    }

    /// True when this side burns a core while it waits.
    pub fn spins(self) -> bool {
        matches!(self, WaitMode::Spin | WaitMode::Poll)
    }

    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "spin" => WaitMode::Spin,
            "event" => WaitMode::Event,
            "hybrid" => WaitMode::Hybrid,
            "block" => WaitMode::Block,
            "poll" => WaitMode::Poll,
            _ => return None,
        })
    }
}

/// Where the two processes of a row run: a benchmark axis, because transports gain or lose
/// differently from it (sockets lose most from being pinned apart: the kernel's wake-up then
/// crosses CPUs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum Placement {
    /// Driver and peer pinned to two different CPUs (the launcher's placement of plant and
    /// controller).
    Split,
    /// Neither pinned: the scheduler places them.
    Free,
    /// Both pinned to the same CPU (only where neither side busy-waits: a spinner would starve
    /// the side it waits for).
    Same,
}

impl Placement {
    /// Every placement, in table order.
    pub const ALL: [Placement; 3] = [Placement::Split, Placement::Free, Placement::Same];

    /// The name on the command line, in tables and in the CSV `placement` column.
    pub fn name(self) -> &'static str {
        match self {
            Placement::Split => "split",
            Placement::Free => "free",
            Placement::Same => "same",
        }
    }

    /// Whether rows of `waits` can run in this placement on `cpus` CPUs.
    pub fn fits(self, waits: WaitPair, cpus: usize) -> bool {
        match self {
            Placement::Split => cpus >= 2,
            Placement::Free => true,
            Placement::Same => !waits.driver.spins() && !waits.peer.spins(),
        }
    }
}

/// The waiting modes of both sides: the driver (the plant's role) and the peer (the controller's).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct WaitPair {
    /// How the driver waits for each command.
    pub driver: WaitMode,
    /// How the peer waits for each state.
    pub peer: WaitMode,
}

impl WaitPair {
    /// Parses `DRIVER/PEER`, e.g. `hybrid/spin`.
    pub fn parse(s: &str) -> Result<Self, String> {
        let (d, p) =
            s.split_once('/').ok_or_else(|| format!("{s:?} is not DRIVER/PEER (e.g. hybrid/spin)"))?;
        let side = |w: &str| {
            WaitMode::parse(w.trim())
                .ok_or_else(|| format!("{w:?} in {s:?} is not one of spin, event, hybrid, block, poll"))
        };
        Ok(Self { driver: side(d)?, peer: side(p)? })
    }

    /// True when both sides spin (two busy loops: on 2 cores nothing else runs meanwhile).
    pub fn both_spin(self) -> bool {
        self.driver.spins() && self.peer.spins()
    }
}

impl fmt::Display for WaitPair {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.driver.name(), self.peer.name())
    }
}

/// The iceoryx2 pairs measured by default: the real pipeline's best realtime pair (plant hybrid,
/// controller spin), its economical default (hybrid/hybrid), pure events, and both spinning (the
/// like-for-like counterpart of the floor; the pipeline's config refuses it).
pub const DEFAULT_ICEORYX2_WAITS: &str = "hybrid/spin,hybrid/hybrid,event/event,spin/spin";

/// The socket pairs measured by default: blocking receive on both sides (the natural usage) and
/// busy-polling on both sides (the counterpart of spinning iceoryx2 and the floor).
pub const DEFAULT_SOCKET_WAITS: &str = "block/block,poll/poll";

/// One row of the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Row {
    /// The transport.
    pub transport: Transport,
    /// The pacing.
    pub pacing: Pacing,
    /// How each side waits.
    pub waits: WaitPair,
    /// Where the two sides run.
    pub placement: Placement,
}

impl fmt::Display for Row {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} {} {} {}",
            self.transport.label(),
            self.pacing.name(),
            self.waits,
            self.placement.name()
        )
    }
}

/// What a run measures: every combination of these that fits.
#[derive(Debug, Clone, Copy)]
pub struct Selection<'a> {
    /// Transports.
    pub transports: &'a [Transport],
    /// Pacings.
    pub pacings: &'a [Pacing],
    /// iceoryx2 wait pairs.
    pub iceoryx2_waits: &'a [WaitPair],
    /// Socket wait pairs.
    pub socket_waits: &'a [WaitPair],
    /// Placements.
    pub placements: &'a [Placement],
    /// CPUs the run may use.
    pub cpus: usize,
}

/// The rows to measure, in table order: per pacing, per transport, per wait pair, per placement
/// (those that fit: see [`Placement::fits`]); duplicates in the selections are dropped. Errors
/// name the pair that does not fit its transport.
pub fn rows(sel: Selection<'_>) -> Result<Vec<Row>, String> {
    let Selection { transports, pacings, iceoryx2_waits, socket_waits, placements, cpus } = sel;
    for (transport, pairs, option) in [
        (Transport::Iceoryx2, iceoryx2_waits, "--iceoryx2-wait"),
        (Transport::Uds, socket_waits, "--socket-wait"),
    ] {
        for pair in pairs {
            if !(transport.accepts(pair.driver) && transport.accepts(pair.peer)) {
                let allowed =
                    if transport == Transport::Iceoryx2 { "spin, event, hybrid" } else { "block, poll" };
                return Err(format!("{option} {pair}: each side must be one of {allowed}"));
            }
        }
    }
    let floor = [WaitPair { driver: WaitMode::Spin, peer: WaitMode::Spin }];
    let mut out: Vec<Row> = Vec::new();
    for &pacing in Pacing::ALL.iter().filter(|p| pacings.contains(p)) {
        for &transport in Transport::ALL.iter().filter(|t| transports.contains(t)) {
            let pairs = match transport {
                Transport::Iceoryx2 => iceoryx2_waits,
                Transport::Uds | Transport::Udp => socket_waits,
                Transport::Shm => &floor[..],
            };
            for &waits in pairs {
                for &placement in Placement::ALL.iter().filter(|p| placements.contains(p)) {
                    let row = Row { transport, pacing, waits, placement };
                    if placement.fits(waits, cpus) && !out.contains(&row) {
                        out.push(row);
                    }
                }
            }
        }
    }
    if out.is_empty() {
        return Err(
            "no rows selected: give at least one transport, pacing, wait pair and placement that fit \
             (same takes no spinning side, split needs two CPUs)"
                .into(),
        );
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pairs(s: &str) -> Vec<WaitPair> {
        s.split(',').map(|p| WaitPair::parse(p).unwrap()).collect()
    }

    #[test]
    fn parses_wait_pairs() {
        let check =
            |s: &str, driver, peer| assert_eq!(WaitPair::parse(s), Ok(WaitPair { driver, peer }), "{s}");
        check("hybrid/spin", WaitMode::Hybrid, WaitMode::Spin);
        check("event/event", WaitMode::Event, WaitMode::Event);
        check("block/poll", WaitMode::Block, WaitMode::Poll);
        check(" spin / hybrid ", WaitMode::Spin, WaitMode::Hybrid);
        for bad in ["hybrid", "spin/", "fast/spin", "spin/spin/spin"] {
            assert!(WaitPair::parse(bad).is_err(), "{bad}");
        }
    }

    fn select<'a>(
        transports: &'a [Transport],
        pacings: &'a [Pacing],
        iceoryx2_waits: &'a [WaitPair],
        socket_waits: &'a [WaitPair],
        placements: &'a [Placement],
    ) -> Selection<'a> {
        Selection { transports, pacings, iceoryx2_waits, socket_waits, placements, cpus: 2 }
    }

    #[test]
    fn default_selection_has_every_row_once() {
        let (iox, sockets) = (pairs(DEFAULT_ICEORYX2_WAITS), pairs(DEFAULT_SOCKET_WAITS));
        let rows = rows(select(&Transport::ALL, &Pacing::ALL, &iox, &sockets, &Placement::ALL)).unwrap();
        // Per pacing: 4 iceoryx2 pairs, 2 per socket, 1 floor, each split and free; on one CPU
        // only the pairs where neither side spins: hybrid/hybrid, event/event, block/block x2.
        assert_eq!(rows.len(), 2 * (2 * (4 + 2 + 2 + 1) + 4));
        assert_eq!(rows[0].to_string(), "iceoryx2 100hz hybrid/spin split");
        assert_eq!(rows[1].to_string(), "iceoryx2 100hz hybrid/spin free");
        assert_eq!(rows[4].to_string(), "iceoryx2 100hz hybrid/hybrid same");
        assert_eq!(rows[21].to_string(), "shm floor 100hz spin/spin free");
        assert_eq!(rows[22].pacing, Pacing::BackToBack);
        // Both sides spin: iceoryx2 spin/spin, the two poll/poll socket rows, the floor.
        assert_eq!(rows.iter().filter(|r| r.waits.both_spin()).count(), 2 * 2 * 4);
        // One CPU: nothing split.
        let one =
            Selection { cpus: 1, ..select(&Transport::ALL, &Pacing::ALL, &iox, &sockets, &Placement::ALL) };
        assert!(rows_of(one).iter().all(|r| r.placement != Placement::Split));
    }

    fn rows_of(sel: Selection<'_>) -> Vec<Row> {
        rows(sel).unwrap()
    }

    #[test]
    fn selection_keeps_table_order_and_drops_duplicates() {
        let rows = rows(select(
            &[Transport::Udp, Transport::Iceoryx2, Transport::Udp],
            &[Pacing::BackToBack],
            &pairs("event/event,event/event"),
            &pairs("block/block"),
            &[Placement::Free, Placement::Split, Placement::Free],
        ))
        .unwrap();
        let names: Vec<String> = rows.iter().map(|r| r.to_string()).collect();
        assert_eq!(
            names,
            [
                "iceoryx2 b2b event/event split",
                "iceoryx2 b2b event/event free",
                "udp loopback b2b block/block split",
                "udp loopback b2b block/block free"
            ]
        );
    }

    #[test]
    fn refuses_pairs_that_do_not_fit_the_transport() {
        let all = &Placement::ALL;
        let e = rows(select(&Transport::ALL, &Pacing::ALL, &pairs("block/spin"), &[], all)).unwrap_err();
        assert!(e.contains("--iceoryx2-wait block/spin"), "{e}");
        let e = rows(select(&Transport::ALL, &Pacing::ALL, &[], &pairs("hybrid/block"), all)).unwrap_err();
        assert!(e.contains("--socket-wait hybrid/block"), "{e}");
        assert!(rows(select(&[], &Pacing::ALL, &[], &[], all)).is_err());
        // Spinning pairs on one CPU only: nothing fits.
        let e = rows(select(&[Transport::Shm], &Pacing::ALL, &[], &[], &[Placement::Same])).unwrap_err();
        assert!(e.contains("same takes no spinning side"), "{e}");
    }
}
