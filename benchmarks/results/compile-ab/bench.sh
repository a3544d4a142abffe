for r in 1 2; do for m in eager-fused compiled-foreach eager-foreach; do
  s=$(date +%s.%N)
  case $m in eager-fused) E="X=1";; compiled-foreach) E="COMPILE=default NOFUSED=1";; eager-foreach) E="NOFUSED=1";; esac
  env $E OMP_NUM_THREADS=1 python sac_hier.py --env-id PandaSlide-v3 --hier --ise self-paced --total-timesteps 3500 --learning-starts 1000 --random-steps 1000 --log-freq 250 --eval-freq 3500 --eval-episodes 1 --checkpoint-freq 0 --threads 1 --runs-dir runs --run-name $m$r > log_$m$r.txt 2>&1
  e=$(date +%s.%N); echo "$m round $r wall $(echo "$e - $s" | bc) s; SPS: $(grep -o 'SPS=[0-9]*' log_$m$r.txt | tr '\n' ' ')"
done; done
