#!/usr/bin/env bash
# The ground-station link measured between two hosts' worth of isolation on one machine: a
# vehicle launch and its ground station in two network namespaces joined by a veth pair (root,
# iproute2), each in its own iceoryx2 domain, over Zenoh. Optionally the link is cut in
# the middle of the flight by taking the veth down: a silent cut (no TCP reset), which only the
# Zenoh lease notices. Prints what each side said of the link, the ground recorder's gaps and
# the vehicle's deadline misses. The link is mutual TLS with keys made for the run; LINK=tcp
# measures plain TCP (--insecure-plain-tcp) instead.
#
#   scripts/ground-link.sh [ITERATIONS] [CUT_AT_S CUT_FOR_S] [-- NETEM...]
#   scripts/ground-link.sh 1                    # one 60 s iteration, link up throughout
#   scripts/ground-link.sh 1 20 5               # the link down from 20 s to 25 s
#   scripts/ground-link.sh 1 0 0 -- delay 5ms loss 1%   # tc netem on the vehicle's veth
#
# The namespaces are removed at the end, on every path. Run it on an idle machine.
set -euo pipefail
cd "$(dirname "$0")/.."
iterations=${1:-1}
cut_at=${2:-0}
cut_for=${3:-0}
netem=()
if [ "${4:-}" = "--" ]; then netem=("${@:5}"); fi
cargo build --release --locked --quiet --features link
target_dir=${CARGO_TARGET_DIR:-target}
case "$target_dir" in /*) ;; *) target_dir="$(pwd)/$target_dir" ;; esac
rlilc="$target_dir/release/rlilc"
out=$(mktemp -d)
cleanup() {
  ip netns pids rlilc-vehicle 2>/dev/null | xargs -r kill 2>/dev/null || true
  ip netns pids rlilc-ground 2>/dev/null | xargs -r kill 2>/dev/null || true
  ip netns del rlilc-vehicle 2>/dev/null || true
  ip netns del rlilc-ground 2>/dev/null || true
}
trap cleanup EXIT
cleanup
ip netns add rlilc-vehicle
ip netns add rlilc-ground
ip link add rlilc-veh type veth peer name rlilc-gnd
ip link set rlilc-veh netns rlilc-vehicle
ip link set rlilc-gnd netns rlilc-ground
ip -n rlilc-vehicle addr add 10.77.0.1/24 dev rlilc-veh
ip -n rlilc-ground addr add 10.77.0.2/24 dev rlilc-gnd
for ns in rlilc-vehicle rlilc-ground; do ip -n "$ns" link set lo up; done
ip -n rlilc-vehicle link set rlilc-veh up
ip -n rlilc-ground link set rlilc-gnd up
if [ ${#netem[@]} -gt 0 ]; then ip netns exec rlilc-vehicle tc qdisc add dev rlilc-veh root netem "${netem[@]}"; fi

link=${LINK:-tls}
common=(--clock realtime --no-learner --iterations "$iterations")
if [ "$link" = tcp ]; then
  common+=(--insecure-plain-tcp)
else
  "$rlilc" link keys "$out/link-keys"
  common+=(--link-keys "$out/link-keys")
fi
ip netns exec rlilc-vehicle "$rlilc" launch --side vehicle --domain glv_ --run-dir "$out/vehicle" \
  --zenoh-listen "$link/10.77.0.1:7447" --summary-json "$out/vehicle.json" "${common[@]}" \
  > "$out/vehicle.out" 2> "$out/vehicle.log" &
vehicle=$!
sleep 1
ip netns exec rlilc-ground "$rlilc" launch --side ground --domain glg_ --run-dir "$out/ground" \
  --zenoh-connect "$link/10.77.0.1:7447" --summary-json "$out/ground.json" "${common[@]}" \
  > "$out/ground.out" 2> "$out/ground.log" &
ground=$!
if [ "$cut_for" != 0 ]; then
  sleep "$cut_at"
  echo "cutting the link for ${cut_for} s (veth down)"
  ip -n rlilc-vehicle link set rlilc-veh down
  sleep "$cut_for"
  ip -n rlilc-vehicle link set rlilc-veh up
fi
wait "$vehicle" || echo "vehicle launch exited $?"
wait "$ground" || echo "ground launch exited $?"
echo "--- vehicle side"
grep -E '^\[link\]' "$out/vehicle.log" || true
grep -E 'realtime:|loop latency' "$out/vehicle.out" || true
echo "--- ground side"
grep -E '^\[link\]|^\[recorder\] wrote' "$out/ground.log" || true
echo "(logs and summaries in $out)"
