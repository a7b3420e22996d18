#!/usr/bin/env bash
# The HTML report of `drivebench check --html` in a real browser (issue 16
# item 5): headless Chromium (Debian's `chromium` package, installed with
# apt-get when missing) opens a report page and the index, and the DOM it
# built must hold the plots with drawn elements, the cause and the index
# link, with not one console message. A probe page that calls
# console.error first proves such messages are caught.
#
# The report: one shipped recording (coastdown, kf5) blessed into a
# temporary corpus with this build, then one LSB more on kf.gain.k[1][1] of
# kf5-thesis.toml (raw and value). Exit 0 pass, 1 a check failed.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! command -v chromium >/dev/null; then
    echo "html-report-check: installing chromium (apt-get)"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium >/dev/null
fi

cargo build --quiet --bin drivebench
bin="$PWD/target/debug/drivebench"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
root="$work/corpus"
mkdir -p "$root/recordings" "$root/golden"
cp -r calibrations "$root/"
cp recordings/coastdown.mcap "$root/recordings/"
printf '[[entry]]\nrecording = "coastdown"\npipelines = ["kf5"]\n' >"$root/golden/manifest.toml"
"$bin" bless --accept --root "$root" >/dev/null

fail() {
    echo "html-report-check: FAIL: $*" >&2
    exit 1
}

# one LSB more on kf.gain.k[1][1], raw and value, whatever the shipped
# calibration holds (read from it, so a redesign does not break this check)
cal="$root/calibrations/kf5-thesis.toml"
read -r old_raw new_raw < <(python3 - "$cal" <<'PY'
import sys, tomllib
from fractions import Fraction
path = sys.argv[1]
text = open(path).read()
k = tomllib.loads(text)["kf"]["gain"]["k"]
assert k["format"] == "I14Q18", k["format"]
raw = k["raw"][1][1]
old_value = repr(k["value"][1][1])
new_raw = raw + 1
# the exact decimal of new_raw / 2^18: it ends after at most 18 digits
new_value = Fraction(new_raw, 1 << 18)
digits = format(new_value.numerator * 10**18 // new_value.denominator, "d").rjust(19, "0")
new_value = (digits[:-18] + "." + digits[-18:]).rstrip("0")
row = k["raw"][1]
old_row = "[" + ", ".join(map(str, row)) + "]"
new_row = "[" + ", ".join(map(str, row[:1] + [new_raw])) + "]"
assert text.count(old_row) == 1 and text.count(old_value) == 1, "kf.gain.k[1][1] not unique"
open(path, "w").write(text.replace(old_row, new_row).replace(old_value, new_value))
print(raw, new_raw)
PY
) || fail "kf.gain.k[1][1] not found once in $cal"

html="$work/html"
set +e
"$bin" check --root "$root" --html "$html" >"$work/check.txt"
status=$?
set -e
[ "$status" = 1 ] || fail "check exited $status, expected 1 (drift): $(cat "$work/check.txt")"
page="$html/coastdown--kf5.html"
[ -f "$page" ] || fail "no page $page"

# Dumps the DOM headless Chromium built from FILE into FILE.dom and its
# console messages into FILE.console.
browse() {
    local profile
    profile=$(mktemp -d -p "$work")
    timeout 120 chromium --headless --no-sandbox --disable-gpu \
        --disable-background-networking --disable-component-update \
        --disable-sync --no-first-run --user-data-dir="$profile" \
        --enable-logging=stderr --v=0 \
        --dump-dom "file://$1" >"$1.dom" 2>"$1.log" || fail "chromium failed on $1: $(tail -5 "$1.log")"
    grep -F ':CONSOLE' "$1.log" >"$1.console" || true
}

probe="$work/probe.html"
echo '<!DOCTYPE html><html><body><script>console.error("drivebench-probe")</script></body></html>' >"$probe"
browse "$probe"
grep -q 'drivebench-probe' "$probe.console" || fail "the probe's console.error was not caught: $(cat "$probe.log")"

browse "$page"
dom="$page.dom"
svgs=$(grep -o '<svg' "$dom" | wc -l)
drawn=$(grep -oE '<(polyline|path|rect|line) ' "$dom" | wc -l)
[ "$svgs" -ge 3 ] || fail "$svgs <svg> elements in the DOM of $page"
[ "$drawn" -ge 10 ] || fail "$drawn drawn elements in the DOM of $page"
grep -qF "calibration entry kf.gain.k[1][1] changed: raw $old_raw -&gt; $new_raw (kf5-thesis.toml)" "$dom" \
    || fail "the cause is not on $page"
grep -qF 'href="index.html"' "$dom" || fail "no index link on $page"
[ ! -s "$page.console" ] || fail "console messages on $page: $(cat "$page.console")"

index="$html/index.html"
browse "$index"
grep -qF 'href="coastdown--kf5.html"' "$index.dom" || fail "the index does not link the case page"
grep -qF 'calibration entry kf.gain.k[1][1] changed' "$index.dom" || fail "the index does not name the cause"
[ ! -s "$index.console" ] || fail "console messages on $index: $(cat "$index.console")"

echo "html-report-check: $svgs <svg> elements, $drawn lines, paths and bars; cause, index link, no console message: pass"
