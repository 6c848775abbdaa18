-- Store a rendered tile exactly once: only if the job and revision are live, the committing
-- consumer still owns the entry and the tile is not committed yet. Returns committed,
-- duplicate, lost, stale or gone; only committed counted anything.
local job_key, done_key, pixels_key, tiles, events, farm_events, stats, assemble, active,
      wake, tile_log = unpack(KEYS)
local job, rev, tile, entry, consumer, pixels, rays, seconds, rect, now, bucket = unpack(ARGS)

local status = redis.call('HGET', job_key, 'status')
if not status then return 'gone' end
if not is_live(status)
    or redis.call('HGET', job_key, 'revision') ~= rev then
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
redis.call('HINCRBY', stats, 'tiles_done', 1)
redis.call('HINCRBY', stats, 'rays', rays)
redis.call('HINCRBYFLOAT', stats, 'tile_s_sum', seconds)
redis.call('HINCRBY', stats, 'tile_s:' .. bucket, 1)
if status == 'queued' then
  status_event(job_key, events, farm_events, job, 'rendering', now)
end
redis.call('XADD', events, 'MAXLEN', '~', EVENTS_MAXLEN, '*', 'type', 'tile', 'tile', tile,
           'rect', rect, 'worker', consumer, 'tiles_done', done)
if done >= tonumber(redis.call('HGET', job_key, 'tiles_total')) then
  redis.call('SADD', assemble, job)
  redis.call('ZREM', active, job)
  wake_assembler(wake, job)
end
return 'committed'
