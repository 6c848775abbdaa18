-- Finish a live job (done, failed or cancelled); a job no longer done keeps no queued tiles.
-- rf:finished gets it by finish time, for the retention sweep.
-- Returns the new status, or the job's status if it was not live ('gone' if it does not exist).
local job_key, tiles, events, farm_events, active, assemble, finished = unpack(KEYS)
local job, new_status, now, err = unpack(ARGS)

local status = redis.call('HGET', job_key, 'status')
if not is_live(status) then return status or 'gone' end
status_event(job_key, events, farm_events, job, new_status, now, err)
if err ~= '' then redis.call('HSET', job_key, 'error', err) end
redis.call('ZREM', active, job)
redis.call('SREM', assemble, job)
redis.call('ZADD', finished, math.floor(tonumber(now) * 1000), job)
-- UNLINK: a huge stream is freed in the background, not while Redis waits
if new_status ~= 'done' then redis.call('UNLINK', tiles) end
return new_status
