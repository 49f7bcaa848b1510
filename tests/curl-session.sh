#!/usr/bin/env bash
# The README's curl session, as a script the e2e tests run against a live `ropetrick serve`:
# create a job from a preset and one from an SVG file, follow them, download the G-code, and run
# a study of two heights.
#
#   tests/curl-session.sh [BASE_URL]        (default http://127.0.0.1:8080)
#
# EPISODES (default 100) sets the training budget; OUT (default: a new temp dir) where the
# downloads go. Needs only bash and curl.
set -euo pipefail
BASE="${1:-http://127.0.0.1:8080}"
EPISODES="${EPISODES:-100}"
OUT="${OUT:-$(mktemp -d)}"
cd "$OUT"

# The job id from a 201 response's Location header (/api/jobs/<id>).
job_id_from_headers() { tr -d '\r' < "$1" | sed -n 's|^[Ll]ocation: .*/api/jobs/\([^/]*\)$|\1|p'; }

# 1. A job from a preset: the paper's straight line, defaults for everything else.
curl -fsS -D preset.headers -o preset.json -X POST "$BASE/api/jobs" \
    -H 'Content-Type: application/json' \
    -d '{"target": {"preset": "line"}, "training": {"episodes": '"$EPISODES"'}}'
PRESET_JOB="$(job_id_from_headers preset.headers)"
echo "created job $PRESET_JOB from the preset"

# 2. A job from an SVG file (multipart: the file as `target`, the rest of the spec as `spec`).
cat > wave.svg <<'SVG'
<svg xmlns="http://www.w3.org/2000/svg" width="12mm" height="6mm" viewBox="0 0 12 6">
  <path d="M 1 3 C 3 0, 5 0, 6 3 S 9 6, 11 3" fill="none" stroke="black"/>
</svg>
SVG
curl -fsS -D svg.headers -o svg.json -X POST "$BASE/api/jobs" \
    -F 'target=@wave.svg;type=image/svg+xml' \
    -F 'spec={"fit": {"width_m": 0.01}, "training": {"episodes": '"$EPISODES"'}};type=application/json'
SVG_JOB="$(job_id_from_headers svg.headers)"
echo "created job $SVG_JOB from wave.svg"

# 3. Follow them: the live event stream (progress per episode) for a few seconds...
curl -sS -N --max-time 3 "$BASE/api/jobs/$PRESET_JOB/events" | head -n 12 || true

# ...then poll the state until each job is done.
for JOB in "$PRESET_JOB" "$SVG_JOB"; do
    while :; do
        STATE="$(curl -fsS "$BASE/api/jobs/$JOB" | grep -o '"state": *"[a-z]*"' | head -n 1 | sed 's/.*"\([a-z]*\)"$/\1/')"
        case "$STATE" in
            succeeded) echo "job $JOB succeeded"; break ;;
            failed|cancelled) echo "job $JOB $STATE" >&2; curl -fsS "$BASE/api/jobs/$JOB" >&2; exit 1 ;;
            *) sleep 2 ;;
        esac
    done
done

# 4. Download the results: metrics (policy and baselines), the pattern, and the G-code.
for JOB in "$PRESET_JOB" "$SVG_JOB"; do
    curl -fsS -o "result-$JOB.json" "$BASE/api/jobs/$JOB/result"
    curl -fsS -o "pattern-$JOB.svg" "$BASE/api/jobs/$JOB/pattern.svg"
    curl -fsS -o "job-$JOB.gcode" "$BASE/api/jobs/$JOB/gcode"
    echo "job $JOB: $(grep -c '^G1' "job-$JOB.gcode") G1 moves in $OUT/job-$JOB.gcode"
done

# 5. A study: a 1 cm line from two heights, one job per value shared by the workers; poll it
#    until every child has finished (the study's own "state" comes before its children's).
curl -fsS -D study.headers -o study-created.json -X POST "$BASE/api/studies" \
    -H 'Content-Type: application/json' \
    -d '{"name": "heights", "spec": {"target": {"preset": "line", "length_m": 0.01}, "training": {"episodes": '"$EPISODES"'}}, "vary": {"nozzle.height_m": [0.03, 0.05]}}'
STUDY="$(tr -d '\r' < study.headers | sed -n 's|^[Ll]ocation: .*/api/studies/\([^/]*\)$|\1|p')"
echo "created study $STUDY"
while :; do
    curl -fsS -o study.json "$BASE/api/studies/$STUDY"
    STATE="$(grep -o '"state": *"[a-z]*"' study.json | head -n 1 | sed 's/.*"\([a-z]*\)"$/\1/')"
    case "$STATE" in
        succeeded) echo "study $STUDY succeeded"; break ;;
        failed|cancelled) echo "study $STUDY $STATE" >&2; cat study.json >&2; exit 1 ;;
        *) sleep 2 ;;
    esac
done
echo "study $STUDY: $(grep -o '"v_star": *[0-9.e-]*' study.json | tr '\n' ' ')"
