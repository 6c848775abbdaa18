-- Pause a queued or rendering job: it leaves rf:active, so no worker takes another of its
-- tiles; the tiles being rendered finish and count (commit takes a paused job's tiles), and a
-- paused job whose last tile comes in that way is assembled as usual. Returns the status after.
local job_key, events, farm_events, active = unpack(KEYS)
local job, now = unpack(ARGS)

local status = redis.call('HGET', job_key, 'status')
if status ~= 'queued' and status ~= 'rendering' then return status or 'gone' end
status_event(job_key, events, farm_events, job, 'paused', now)
redis.call('ZREM', active, job)
return 'paused'
