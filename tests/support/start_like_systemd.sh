#!/bin/sh
# What `systemctl enable --now --no-block nuni.service` does, for a root
# under a temporary folder: the unit's LoadCredential=nuni:/etc/nuni/credentials
# (each file handed over as nuni_FILE in $CREDENTIALS_DIRECTORY), its
# StateDirectory=nuni, its ExecStart (JSON logs), and the daemon left running
# in the background. The API listens on a free loopback port; the log says
# where ("local API listening").
#
#   start_like_systemd.sh ROOT NUNI      (NUNI_CONFIG names the configuration)
set -eu
root=$1
nuni=$2
creds="$root/run/credentials/nuni.service"
state="$root/var/lib/nuni"
mkdir -p "$creds" "$state"
chmod 700 "$creds" "$state"
for f in "$root"/etc/nuni/credentials/*; do
  [ -f "$f" ] && cp "$f" "$creds/nuni_$(basename "$f")"
done
CREDENTIALS_DIRECTORY="$creds" STATE_DIRECTORY="$state" \
  "$nuni" --log-format json run --config "$NUNI_CONFIG" --listen 127.0.0.1:0 \
  </dev/null >"$root/daemon.out" 2>"$root/daemon.log" &
echo $! >"$root/daemon.pid"
