-- Store a rendered tile exactly once: only if the job and revision are live, the task is of the
-- job's current pass, the committing consumer still owns the entry and the tile is not
-- committed yet. Returns committed, duplicate, lost, stale or gone; only committed counted
-- anything. A progressive job's tile also leaves its state for the next pass (none: the tile is
-- settled), its samples per pixel and its next pass's predicted cost; the tile's cost predicted
-- for this pass counts as done (the ETA's, views.py). The pass's last tile hands the job to the
-- assembler, which queues the next pass or assembles the image.
local job_key, done_key, pixels_key, tiles, events, farm_events, stats, assemble, active,
      wake, tile_log, state_key, spp_key, settled, cost_key = unpack(KEYS)
local job, rev, tile, entry, consumer, pixels, rays, seconds, rect, now, bucket, pass,
      state, spp, next_cost = unpack(ARGS)

local status = redis.call('HGET', job_key, 'status')
if not status then return 'gone' end
local progressive = redis.call('HGET', job_key, 'progressive') == '1'
local this_pass = 1
if progressive then this_pass = tonumber(redis.call('HGET', job_key, 'pass')) + 1 end
if not is_live(status)
    or redis.call('HGET', job_key, 'revision') ~= rev or tonumber(pass) ~= this_pass then
  pcall(redis.call, 'XACK', tiles, GROUP, entry)
  return 'stale'
end
local ok, p = pcall(redis.call, 'XPENDING', tiles, GROUP, entry, entry, 1)
if not ok or #p == 0 or p[1][2] ~= consumer then return 'lost' end
local deliveries = p[1][4]
redis.call('XACK', tiles, GROUP, entry)
redis.call('XDEL', tiles, entry)
if redis.call('SADD', done_key, tile) == 0 then return 'duplicate' end
redis.call('HSET', pixels_key, tile, pixels)
redis.call('HSET', tile_log, tile, consumer .. '\t' .. seconds .. '\t' .. deliveries)  -- task view
local done = redis.call('HINCRBY', job_key, 'tiles_done', 1)
redis.call('HINCRBY', job_key, 'rays', rays)
redis.call('HINCRBYFLOAT', job_key, 'worker_seconds', seconds)
redis.call('HINCRBYFLOAT', job_key, 'pass_seconds', seconds)
local predicted = redis.call('HGET', cost_key, tile)
if predicted then redis.call('HINCRBYFLOAT', job_key, 'cost_done', predicted) end
if progressive then
  redis.call('HSET', spp_key, tile, spp)
  if state == '' then
    redis.call('HDEL', state_key, tile)
    redis.call('HDEL', cost_key, tile)
    redis.call('SADD', settled, tile)
  else
    redis.call('HSET', state_key, tile, state)
    redis.call('HSET', cost_key, tile, next_cost)
    redis.call('HINCRBYFLOAT', job_key, 'pass_next', next_cost)
  end
end
redis.call('HINCRBY', stats, 'tiles_done', 1)
redis.call('HINCRBY', stats, 'rays', rays)
redis.call('HINCRBYFLOAT', stats, 'tile_s_sum', seconds)
redis.call('HINCRBY', stats, 'tile_s:' .. bucket, 1)
if status == 'queued' then
  status_event(job_key, events, farm_events, job, 'rendering', now)
end
redis.call('XADD', events, 'MAXLEN', '~', EVENTS_MAXLEN, '*', 'type', 'tile', 'tile', tile,
           'rect', rect, 'worker', consumer, 'tiles_done', done, 'pass', this_pass)
if done >= tonumber(redis.call('HGET', job_key, 'tiles_total')) then
  if progressive then  -- the pass is over: `pass` counts it (the next is the assembler's call)
    redis.call('HSET', job_key, 'pass', this_pass)
    redis.call('XADD', events, 'MAXLEN', '~', EVENTS_MAXLEN, '*', 'type', 'pass',
               'pass', this_pass, 'passes', redis.call('HGET', job_key, 'passes'))
  end
  redis.call('SADD', assemble, job)
  redis.call('ZREM', active, job)
  wake_assembler(wake, job)
end
return 'committed'
