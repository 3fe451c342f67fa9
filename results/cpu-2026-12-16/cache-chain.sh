export XLA_FLAGS='--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true'
cd /work/main
count() { ls /tmp/sw/.jax-cache 2>/dev/null | wc -l; }
t0=$(date +%s)
.venv/bin/python -m experiments.sweep --env mt5 --algos ate-ppo --seeds 1 --set batch_size=2500 --set n_epochs=3 --set opt_epochs=1 --set eval_episodes=1 --no-analysis --checkpoint-every 1 --max-minutes 0.01 --out /tmp/sw/run > /tmp/sw/fresh.log 2>&1
echo "fresh exit $? $(( $(date +%s) - t0 )) s cache entries $(count)"
for r in 1 2; do t0=$(date +%s)
.venv/bin/python -m experiments.sweep --resume /tmp/sw/run --max-minutes 0.01 > /tmp/sw/resume$r.log 2>&1
echo "resume$r exit $? $(( $(date +%s) - t0 )) s cache entries $(count)"; done
