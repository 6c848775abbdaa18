-- Append the farm's running totals (rf:stats tiles_done and rays) to rf:history, unless its
-- newest sample is younger than the period: returns 1 when it wrote, 0 when not. The check and
-- the write are one step, so API processes that all call this write one sample per period
-- between them. Times are Redis's own clock (TIME, and the id XADD gives the entry): one clock
-- for every process. Not prefixed with lib.lua (worker/history.py's own script).
local history, stats = KEYS[1], KEYS[2]
local period_ms, maxlen = tonumber(ARGV[1]), ARGV[2]
local t = redis.call('TIME')
local now = tonumber(t[1]) * 1000 + math.floor(tonumber(t[2]) / 1000)
local last = redis.call('XREVRANGE', history, '+', '-', 'COUNT', 1)
if #last > 0 and now - tonumber(string.match(last[1][1], '^%d+')) < period_ms then
  return 0
end
local v = redis.call('HMGET', stats, 'tiles_done', 'rays')
redis.call('XADD', history, 'MAXLEN', '~', maxlen, '*', 'tiles_done', v[1] or '0',
           'rays', v[2] or '0')
return 1
