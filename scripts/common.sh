# Sourced by the scripts in scripts/ (set NAME first): the options they share, then scripts/setup.sh.
#   --out DIR      where the script writes (default runs/<NAME> in the repository)
#   --wheels DIR   install the wheels in DIR first (as WHEELS=DIR; see scripts/setup.sh)
#   -h, --help     the calling script's header
# Every other argument is left, in order, in the array ARGS. Runs from the repository root.
out=
ARGS=()
while [ $# -gt 0 ]; do
  case $1 in
    --out) out=$2; shift 2 ;;
    --out=*) out=${1#--out=}; shift ;;
    --wheels) WHEELS=$2; shift 2 ;;
    --wheels=*) WHEELS=${1#--wheels=}; shift ;;
    -h|--help) sed -n '2,/^set /p' "$0" | grep '^#' | cut -c3-; exit 0 ;;
    *) ARGS+=("$1"); shift ;;
  esac
done
# paths given by the caller are relative to where it was called from
case ${out:-} in ""|/*) ;; *) out=$PWD/$out ;; esac
case ${WHEELS:-} in ""|/*) ;; *) WHEELS=$PWD/$WHEELS ;; esac
cd "$(dirname "${BASH_SOURCE[0]}")/.." || exit 1
out=${out:-$PWD/runs/$NAME}
source scripts/setup.sh || exit 1
