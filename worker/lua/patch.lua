-- Change a job's priority and/or name (PATCH /jobs/{id}): its record, and rf:active if it is
-- there (XX: a paused or finished job is not put back), so the next tile any worker takes sees
-- the new priority. ARGS: job, priority ('' to keep), set_name ('1' or ''), name. Returns 1,
-- or 0 if there is no such job.
local job_key, active = unpack(KEYS)
local job, priority, set_name, name = unpack(ARGS)

if redis.call('EXISTS', job_key) == 0 then return 0 end
if priority ~= '' then
  redis.call('HSET', job_key, 'priority', priority)
  redis.call('ZADD', active, 'XX', tonumber(priority), job)
end
if set_name == '1' then redis.call('HSET', job_key, 'name', name) end
return 1
