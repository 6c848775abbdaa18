-- Start a progressive job's next pass, once its pass `after` is over (every tile committed): the
-- done set starts again from the settled tiles (no later pass refines them), the pass's cost
-- model from the predicted costs the pass before left (rf:job:{id}:cost), and the job goes back
-- to the workers (rf:active) unless it is paused. The tiles themselves are queued after this,
-- most expensive first (queue_tiles.lua). Returns the number of tiles the pass renders, or -1
-- when it cannot start (not live, another pass, already started, or finishing).
local job_key, done_key, settled, cost_key, assemble, active, events, farm_events = unpack(KEYS)
local job, after, now = unpack(ARGS)

local status = redis.call('HGET', job_key, 'status')
if not is_live(status) or redis.call('HGET', job_key, 'pass') ~= after
    or redis.call('HGET', job_key, 'finishing') == '1'
    or tonumber(after) >= tonumber(redis.call('HGET', job_key, 'passes')) then
  return -1
end
local total = tonumber(redis.call('HGET', job_key, 'tiles_total'))
if tonumber(redis.call('HGET', job_key, 'tiles_done')) < total then return -1 end
redis.call('DEL', done_key)
local left = total
if redis.call('SCARD', settled) > 0 then
  redis.call('SUNIONSTORE', done_key, settled)
  left = total - redis.call('SCARD', done_key)
end
if left <= 0 then  -- every tile settled: the image is final, the plan was shorter
  redis.call('HSET', job_key, 'passes', after)
  return 0
end
local cost = 0
for _, c in ipairs(redis.call('HVALS', cost_key)) do cost = cost + tonumber(c) end
redis.call('HSET', job_key, 'tiles_done', total - left, 'pass_started_at', now,
           'pass_seconds', 0, 'pass_next', 0, 'cost_done', 0, 'cost_total', cost)
redis.call('SREM', assemble, job)
if status ~= 'paused' then
  redis.call('ZADD', active, tonumber(redis.call('HGET', job_key, 'priority')), job)
end
return left
