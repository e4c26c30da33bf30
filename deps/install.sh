#!/bin/sh
# Install the Debian packages in deps/debian-packages.txt that are missing.
#   sh deps/install.sh          install what is missing (apt-get, as root)
#   sh deps/install.sh --check  only report; exit 1 and print the command
set -u
here=$(dirname "$0")
pkgs=$(grep -v '^[[:space:]]*#' "$here/debian-packages.txt" | tr -s ' \n' ' ')
missing=""
for p in $pkgs; do
    st=$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null)
    case "$st" in
        *"install ok installed"*) ;;
        *) missing="$missing $p" ;;
    esac
done
[ -z "$missing" ] && exit 0
cmd="apt-get install -y --no-install-recommends$missing"
if [ "${1:-}" = "--check" ]; then
    echo "shdda: missing Debian packages:$missing" >&2
    echo "shdda: run 'make deps' or: sudo $cmd" >&2
    exit 1
fi
if [ "$(id -u)" != 0 ]; then
    echo "shdda: missing Debian packages:$missing" >&2
    echo "shdda: not root; run: sudo apt-get update && sudo $cmd" >&2
    exit 1
fi
echo "shdda: installing:$missing" >&2
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq >/dev/null && apt-get install -y -qq --no-install-recommends $missing >/dev/null
