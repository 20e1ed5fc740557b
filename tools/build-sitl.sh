#!/usr/bin/env bash
# Build ArduPilot's ArduCopter SITL from pinned commits (issue 14; notes/ardupilot-sitl.md).
#
# usage: tools/build-sitl.sh [DEST]            (DEST defaults to /work/sitl)
#
# Sources: each repository is taken from $SITL_MIRROR/<owner>+<name>/repo when that bare git
# directory exists (as the session's fetch tool leaves them), otherwise fetched by commit
# from https://github.com/<owner>/<name>. Build dependencies go into DEST/venv, never into
# the project's virtual environment. Result: DEST/ardupilot/build/sitl/bin/arducopter.
set -euo pipefail

DEST=${1:-/work/sitl}
SITL_MIRROR=${SITL_MIRROR:-/work/.mirror}
JOBS=${JOBS:-$(nproc)}
SRC=$DEST/ardupilot

# path  owner/name  commit
PINS=(
  '.                             blitzy-public-samples/ardupilot-blitzy 90700977c553d2dfd95a305acf1c3e098e4d9477'
  'modules/waf                   ArduPilot/waf              35eadbb64e2052099a853b571e507c33032b392c'
  'modules/mavlink               ArduPilot/mavlink          9b4f3a6eaba28b28d9d2f5915cc7af51f9b56191'
  'modules/mavlink/pymavlink     ArduPilot/pymavlink        03f7c29949d074275725ef116419ae098aafc5df'
  'modules/littlefs              ArduPilot/littlefs         34be692aafaaf4319a18e415b08aa4332697408b'
  'modules/DroneCAN/DSDL         dronecan/DSDL              1b2118cf358027453830ef644838a3bedb9411ea'
  'modules/DroneCAN/libcanard    dronecan/libcanard         b2da417dfcbc0a4b617aeaa0d680dc357b233172'
  'modules/DroneCAN/pydronecan   dronecan/pydronecan        1f494e9a56ac9930f1e11c2f453789414b10d54e'
  'modules/DroneCAN/dronecan_dsdlc dronecan/dronecan_dsdlc  bd9124715cc7cbb9bbe3f3270da0edb020507816'
)

missing_paths() {  # missing_paths GITDIR COMMIT: paths of blobs the repository lacks
  local listing
  listing=$(git --git-dir="$1" ls-tree -r "$2" | awk -F'\t' '{split($1, a, " ")} a[2] == "blob" {print a[3] "\t" $2}')
  grep -F -f <(cut -f1 <<<"$listing" | git --git-dir="$1" cat-file --batch-check \
                 | awk '$2 == "missing" {print $1}') <<<"$listing" | cut -f2 || true
}

extract() {  # extract REPO COMMIT DIR: the tree of REPO at COMMIT into DIR
  local repo=$1 commit=$2 dir=$3 mirror=$SITL_MIRROR/${1/\//+}/repo
  mkdir -p "$dir"
  if [ -d "$mirror" ]; then
    # a mirror may lack its largest blobs (ARM libraries, images): SITL uses none of them;
    # leave them out by pathspec and say which
    local -a skip=()
    local path
    while IFS= read -r path; do
      echo "  left out (absent in mirror): $path"
      skip+=(":(exclude,literal)$path")
    done < <(missing_paths "$mirror" "$commit")
    git --git-dir="$mirror" archive --format=tar "$commit" -- . "${skip[@]}" | tar -x -C "$dir"
  else
    local tmp
    tmp=$(mktemp -d)
    git -C "$tmp" init -q
    git -C "$tmp" fetch -q --depth 1 "https://github.com/$repo" "$commit"
    git -C "$tmp" archive --format=tar FETCH_HEAD | tar -x -C "$dir"
    rm -rf "$tmp"
  fi
}

if [ ! -e "$SRC/.sources-done" ]; then
  rm -rf "$SRC"
  for pin in "${PINS[@]}"; do
    read -r path repo commit <<<"$pin"
    echo "source: $repo@${commit:0:10} -> $path"
    rm -rf "${SRC:?}/$path"
    extract "$repo" "$commit" "$SRC/$path"
  done
  # waf needs the tree to be a git repository
  git -C "$SRC" init -q
  git -C "$SRC" add -A
  git -C "$SRC" -c user.name=sitl -c user.email=sitl@localhost commit -q -m 'pinned sources'
  touch "$SRC/.sources-done"
fi

if [ ! -x "$DEST/venv/bin/python" ]; then
  python3 -m venv "$DEST/venv"
  "$DEST/venv/bin/pip" install -q empy==3.3.4 future lxml pexpect ptyprocess dronecan \
    pymavlink pyserial setuptools
fi

export PATH=$DEST/venv/bin:$PATH
cd "$SRC"
./waf configure --board sitl --no-submodule-update --disable-networking
./waf copter -j"$JOBS"
ls -l "$SRC/build/sitl/bin/arducopter"
