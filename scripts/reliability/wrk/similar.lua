-- wrk script: GET /v1/shapes/{random stored id}/similar?k=K
-- env: TDS_IDS (file with one shape id per line), TDS_K (default 10), TDS_EXTRA (appended to
-- the query string, e.g. "&exact=true" or "&label=class-7"; default none), TDS_PATH (when
-- set, every request is GET TDS_PATH instead, e.g. "/healthz": the HTTP floor).
-- Prints one line `WRK_JSON {...}` with latency percentiles (ms), requests, errors and
-- per-status counts, which scripts/reliability/load.py parses.
local counter = 0
local threads = {}

function setup(thread)
  counter = counter + 1
  thread:set("tid", counter)
  table.insert(threads, thread)
end

function init(args)
  ids = {}
  local path = os.getenv("TDS_IDS") or "ids.txt"
  for line in io.lines(path) do
    if #line > 0 then ids[#ids + 1] = line end
  end
  k = os.getenv("TDS_K") or "10"
  extra = os.getenv("TDS_EXTRA") or ""
  fixed_path = os.getenv("TDS_PATH")
  math.randomseed(os.time() * 1000 + tid)
  statuses = {}
end

function request()
  if fixed_path and #fixed_path > 0 then return wrk.format("GET", fixed_path) end
  local id = ids[math.random(#ids)]
  return wrk.format("GET", "/v1/shapes/" .. id .. "/similar?k=" .. k .. extra)
end

function response(status, headers, body)
  local s = tostring(status)
  statuses[s] = (statuses[s] or 0) + 1
end

function done(summary, latency, requests)
  local merged = {}
  for _, t in ipairs(threads) do
    local st = t:get("statuses")
    if st then
      for s, n in pairs(st) do merged[s] = (merged[s] or 0) + n end
    end
  end
  local parts = {}
  for s, n in pairs(merged) do parts[#parts + 1] = string.format('"%s": %d', s, n) end
  local e = summary.errors
  io.write(string.format(
    'WRK_JSON {"requests": %d, "duration_us": %d, "p50_ms": %.3f, "p90_ms": %.3f, "p99_ms": %.3f, ' ..
    '"p999_ms": %.3f, "max_ms": %.3f, "mean_ms": %.3f, "errors": {"connect": %d, "read": %d, ' ..
    '"write": %d, "status": %d, "timeout": %d}, "statuses": {%s}}\n',
    summary.requests, summary.duration,
    latency:percentile(50) / 1000, latency:percentile(90) / 1000, latency:percentile(99) / 1000,
    latency:percentile(99.9) / 1000, latency.max / 1000, latency.mean / 1000,
    e.connect, e.read, e.write, e.status, e.timeout, table.concat(parts, ", ")))
end
