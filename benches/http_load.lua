-- wrk script: POST /generate with the body in $BODY (JSON), counting non-200 answers.
--   BODY='{"target":[0.36,-0.16,0.12],"rate_hz":20}' wrk -t1 -c32 -d10s --latency \
--     -s benches/http_load.lua http://127.0.0.1:8080/generate
wrk.method = "POST"
wrk.headers["Content-Type"] = "application/json"
wrk.body = os.getenv("BODY") or '{"target":[0.36,-0.16,0.12]}'

local failures = 0
function response(status, headers, body)
  if status ~= 200 then
    failures = failures + 1
    if failures == 1 then
      io.stderr:write("first non-200 answer: " .. status .. " " .. body .. "\n")
    end
  end
end

function done(summary, latency, requests)
  io.write(string.format("non-200 answers: %d\n", failures))
  io.write(string.format("p50 %.3f ms, p90 %.3f ms, p99 %.3f ms, max %.3f ms\n",
    latency:percentile(50) / 1000, latency:percentile(90) / 1000,
    latency:percentile(99) / 1000, latency.max / 1000))
end
