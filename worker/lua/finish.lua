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
-- the farm's counters (rf:stats, KEYS[8]): jobs finished by status; a done job's seconds from
-- its submission, in the histogram buckets that follow the script's own ARGS (queue.py's
-- JOB_SECONDS_BUCKETS)
local stats = KEYS[8]
redis.call('HINCRBY', stats, 'jobs_' .. new_status, 1)
if new_status == 'done' then
  local seconds = tonumber(now) - tonumber(redis.call('HGET', job_key, 'created_at'))
  local le = '+Inf'
  for i = 5, #ARGS do
    if seconds <= tonumber(ARGS[i]) then le = ARGS[i]; break end
  end
  redis.call('HINCRBYFLOAT', stats, 'job_s_sum', seconds)
  redis.call('HINCRBY', stats, 'job_s:' .. le, 1)
end
return new_status
