-- Give up on a tile: acknowledge it, record it in the dead-letter stream, and fail its job if
-- the job is still live (the other jobs go on).
local job_key, tiles, events, farm_events, active, assemble, dead, stats, finished,
      errors = unpack(KEYS)
local job, entry, tile, deliveries, consumer, now, err = unpack(ARGS)

pcall(redis.call, 'XACK', tiles, GROUP, entry)
redis.call('XADD', dead, '*', 'job', job, 'tile', tile, 'deliveries', deliveries,
           'consumer', consumer, 'error', err, 'at', now)
redis.call('HINCRBY', stats, 'dead_letters', 1)
redis.call('HSET', errors, tile, consumer .. '\t' .. deliveries .. '\t' .. err)  -- task view
local status = redis.call('HGET', job_key, 'status')
if is_live(status) then
  redis.call('HSET', job_key, 'error', err)
  status_event(job_key, events, farm_events, job, 'failed', now, err)
  redis.call('HINCRBY', stats, 'jobs_failed', 1)
  redis.call('ZREM', active, job)
  redis.call('SREM', assemble, job)
  redis.call('ZADD', finished, math.floor(tonumber(now) * 1000), job)
  redis.call('UNLINK', tiles)
end
return 1
