#!/usr/bin/env bash
# Cuts, degrades and heals one compose container's mesh link by hand, from the host (root),
# inside the container's network namespace. The containers need no NET_ADMIN.
#
#   bash deploy/impair.sh SERVICE cut            # drop everything in and out of its mesh interface
#   bash deploy/impair.sh SERVICE loss 0.2       # drop 20 % of what it sends
#   bash deploy/impair.sh SERVICE rate 256       # limit what it sends to 256 kbit/s (tbf)
#   bash deploy/impair.sh SERVICE heal           # remove all of it
#   bash deploy/impair.sh SERVICE show
#
# Uses nftables + tc tbf, like the simulator's NftTbfBackend (sim/src/impair), which works on
# kernels without sch_netem; where netem exists, `tc qdisc replace dev DEV root netem ...`
# in the same namespace adds delay too. Set COMPOSE_PROJECT_NAME / -p as for docker-compose
# (default: the directory name, `deploy`).
set -euo pipefail
cd "$(dirname "$0")"

[ $# -ge 2 ] || { sed -n '2,15p' "$0"; exit 2; }
service="$1"; action="$2"; value="${3:-}"
[ "$(id -u)" = 0 ] || { echo "impair.sh: needs root (nft and tc in another network namespace)" >&2; exit 1; }

id=$(docker-compose ps -q "$service")
[ -n "$id" ] || { echo "impair.sh: no running container for $service" >&2; exit 1; }
pid=$(docker inspect -f '{{.State.Pid}}' "$id")
ip_addr=$(docker inspect -f '{{range $k, $v := .NetworkSettings.Networks}}{{$k}} {{$v.IPAddress}}{{"\n"}}{{end}}' "$id" \
    | awk '$1 ~ /_mesh$/ { print $2 }')
[ -n "$ip_addr" ] || { echo "impair.sh: $service is not on the mesh network" >&2; exit 1; }
ns() { nsenter -t "$pid" -n "$@"; }
dev=$(ns ip -o -4 addr show | awk -v ip="$ip_addr" 'index($4, ip "/") == 1 { sub(/@.*/, "", $2); print $2 }')
table="meshslam_impair_${dev//[^A-Za-z0-9]/_}"

load() { # load RULES_OUT RULES_IN
    ns nft -f - <<EOF
table inet $table
delete table inet $table
table inet $table {
 chain egress {
  type filter hook postrouting priority 0; policy accept;
  $1
 }
 chain ingress {
  type filter hook prerouting priority 0; policy accept;
  $2
 }
}
EOF
}

case "$action" in
    cut) load "oifname \"$dev\" counter drop" "iifname \"$dev\" counter drop" ;;
    loss)
        n=$(awk -v p="$value" 'BEGIN { if (p < 0 || p > 1) exit 1; printf "%d", p * 10000 + 0.5 }') \
            || { echo "impair.sh: loss must be in 0..1" >&2; exit 2; }
        load "oifname \"$dev\" numgen random mod 10000 < $n counter drop" "" ;;
    rate) ns tc qdisc replace dev "$dev" root tbf rate "${value}kbit" burst 32kbit latency 400ms ;;
    heal)
        ns nft delete table inet "$table" 2>/dev/null || true
        ns tc qdisc del dev "$dev" root 2>/dev/null || true ;;
    show) ns nft list table inet "$table" 2>/dev/null || echo "(no nft table)"; ns tc qdisc show dev "$dev" ;;
    *) echo "impair.sh: unknown action $action" >&2; exit 2 ;;
esac
echo "$service ($ip_addr on $dev): $action ${value}"
