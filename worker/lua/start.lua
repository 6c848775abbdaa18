-- A worker took the job's first tile: a queued job is now rendering.
local job_key, events, farm_events = unpack(KEYS)
local job, now = unpack(ARGS)

if redis.call('HGET', job_key, 'status') == 'queued' then
  status_event(job_key, events, farm_events, job, 'rendering', now)
end
return 1
