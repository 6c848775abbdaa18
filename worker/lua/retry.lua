-- Retry a failed job: live again, its committed tiles kept, the others (its dead-lettered
-- tiles, and any that were queued when it failed) queued afresh by the reconciler with new
-- delivery counts. The revision goes up, so no tile of the failed run can still commit, and a
-- new stream and group replace the old (deleted when the job failed), and the job's blocklist
-- is cleared. Returns the status after.
local job_key, tiles, events, farm_events, active, finished, scan, seen, fails,
      blocked = unpack(KEYS)
local job, now = unpack(ARGS)

local status = redis.call('HGET', job_key, 'status')
if status ~= 'failed' then return status or 'gone' end
redis.call('HINCRBY', job_key, 'revision', 1)
redis.call('HSET', job_key, 'error', '', 'finished_at', '')
redis.call('UNLINK', tiles, scan, seen, fails, blocked)  -- a fresh start: no worker kept off
redis.call('XGROUP', 'CREATE', tiles, GROUP, '0', 'MKSTREAM')
local back = 'queued'
if redis.call('HGET', job_key, 'started_at') ~= '' then back = 'rendering' end
status_event(job_key, events, farm_events, job, back, now)
redis.call('ZREM', finished, job)
redis.call('ZADD', active, tonumber(redis.call('HGET', job_key, 'priority')), job)
return back
