-- The cost probe of a job is over: its worker has queued the tiles (most expensive first) and
-- stored their predicted costs; the probe's task is acknowledged and the job's cost model
-- starts (cost_total, the sum of the predictions). Only the consumer that holds the probe, on a
-- live job of the same revision, ends it. Returns 1, or 0 (then nothing changed).
local job_key, tiles = unpack(KEYS)
local job, entry, consumer, rev, cost_total, now = unpack(ARGS)

if not is_live(redis.call('HGET', job_key, 'status'))
    or redis.call('HGET', job_key, 'revision') ~= rev or owner(tiles, entry) ~= consumer then
  return 0
end
redis.call('XACK', tiles, GROUP, entry)
redis.call('XDEL', tiles, entry)
-- the ETA's clock starts with the tiles (pass_started_at), not with the probe
redis.call('HSET', job_key, 'probe', 'done', 'cost_total', cost_total, 'cost_done', 0,
           'pass_started_at', now)
return 1
