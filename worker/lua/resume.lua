-- Resume a paused job: rendering again if it had started, else queued; back in rf:active at
-- its priority (read here, so that a priority changed meanwhile holds) unless every tile is
-- committed already (then the assembler has it). Returns the status after.
local job_key, events, farm_events, active = unpack(KEYS)
local job, now = unpack(ARGS)

local status = redis.call('HGET', job_key, 'status')
if status ~= 'paused' then return status or 'gone' end
local back = 'queued'
if redis.call('HGET', job_key, 'started_at') ~= '' then back = 'rendering' end
status_event(job_key, events, farm_events, job, back, now)
local done = tonumber(redis.call('HGET', job_key, 'tiles_done'))
if done < tonumber(redis.call('HGET', job_key, 'tiles_total')) then
  redis.call('ZADD', active, tonumber(redis.call('HGET', job_key, 'priority')), job)
end
return back
