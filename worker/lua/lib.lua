-- Prepended by worker/queue.py to every script. The protocol's constants are the first ARGV of
-- every call, in the order of queue.py's CONSTANTS (their one definition): the tile streams'
-- consumer group, the events streams' cap, the wake list's cap. The script's own arguments
-- follow them, in ARGS.
local GROUP = ARGV[1]
local EVENTS_MAXLEN = ARGV[2]
local WAKE_MAXLEN = tonumber(ARGV[3])
local ARGS = {unpack(ARGV, 4)}  -- 4: after the three above (a fourth moves it)

-- the consumer that holds the stream entry, or false (not pending, or no stream)
local function owner(stream, id)
  local ok, p = pcall(redis.call, 'XPENDING', stream, GROUP, id, id, 1)
  if not ok or #p == 0 then return false end
  return p[1][2]
end

-- a job whose tiles may still be taken or committed: queued, rendering, or paused (its workers
-- take no new tile, the ones being rendered finish and count)
local function is_live(status)
  return status == 'queued' or status == 'rendering' or status == 'paused'
end

-- set the job's status (and its start or finish time) and say so on both events streams
local function status_event(job_key, events, farm_events, job, status, now, err)
  redis.call('HSET', job_key, 'status', status)
  if status == 'rendering' and redis.call('HGET', job_key, 'started_at') == '' then
    redis.call('HSET', job_key, 'started_at', now)  -- the first time only (resume, retry)
  end
  if status == 'done' or status == 'failed' or status == 'cancelled' then
    redis.call('HSET', job_key, 'finished_at', now)
  end
  redis.call('XADD', events, 'MAXLEN', '~', EVENTS_MAXLEN, '*', 'type', 'status',
             'status', status, 'error', err or '')
  redis.call('XADD', farm_events, 'MAXLEN', '~', EVENTS_MAXLEN, '*', 'type', 'status',
             'job', job, 'status', status)
end

-- hand a complete job to the assembler: rf:assemble, and a wake-up on the capped wake list
local function wake_assembler(wake, job)
  redis.call('LPUSH', wake, job)
  redis.call('LTRIM', wake, 0, WAKE_MAXLEN - 1)
end
