-- A tile's render raised on this worker (its scene built: the fault may be the worker's, not
-- the scene's). Record the error (the task view) and the worker's failures on the job; at
-- block_after failures the worker is kept off the job (rf:job:{id}:blocked, as Flamenco's
-- blocklist). A tile delivered max_deliveries times is given up on: 'dead' (the caller
-- dead-letters it, failing the job). Else the tile goes back: still pending, its idle time set
-- past the lease (JUSTID: no extra delivery counted), so the next reclaim by any worker takes
-- it. Returns 'dead', 'blocked' (released, and this worker now kept off) or 'released'.
local tiles, errors, fails, blocked = unpack(KEYS)
local entry, tile, consumer, deliveries, err, block_after, max_deliveries, lease_ms =
      unpack(ARGS)

redis.call('HSET', errors, tile, consumer .. '\t' .. deliveries .. '\t' .. err)
local n = redis.call('HINCRBY', fails, consumer, 1)
local out = 'released'
if n >= tonumber(block_after) then
  redis.call('SADD', blocked, consumer)
  out = 'blocked'
end
if tonumber(deliveries) >= tonumber(max_deliveries) then return 'dead' end
local ok = pcall(redis.call, 'XCLAIM', tiles, GROUP, consumer, 0, entry, 'IDLE', lease_ms,
                 'JUSTID')
if not ok then return 'dead' end  -- the stream is gone: nothing to hand back
return out
