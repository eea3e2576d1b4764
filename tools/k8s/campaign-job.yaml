# tools/k8s/campaign-job.yaml -- an amt-hil campaign as a Kubernetes Indexed
# Job: 4 pods, pod I runs shard I/4 and writes /results/shard-I on a shared
# PersistentVolumeClaim. Needs Kubernetes >= 1.26 (podFailurePolicy).
#
# IMAGE: amt-hil:latest is a placeholder. Build it from the repo (release
# binary on PATH as `amt-hil`, the scenarios/ folder in the working dir), push
# it where the cluster can pull it, and set `image:` below.
#
# RUN
#   kubectl apply -f tools/k8s/campaign-job.yaml
#   kubectl wait --for=condition=complete --timeout=30m job/amt-hil-campaign
#   (re-run: kubectl delete job amt-hil-campaign first; Job specs are immutable)
#
# MERGE (verdicts come from the merged report, not from the Job's status)
#   a) follow-up pod on the same claim:
#        kubectl run amt-hil-merge --rm -i --restart=Never --image=amt-hil:latest \
#          --overrides='{"spec":{"volumes":[{"name":"r","persistentVolumeClaim":{"claimName":"amt-hil-results"}}],
#            "containers":[{"name":"m","image":"amt-hil:latest","volumeMounts":[{"name":"r","mountPath":"/results"}],
#            "command":["sh","-c","amt-hil campaign merge /results/shard-* --out /results/merged"]}]}}'
#      exit 12 = merged fine, some verdicts failed; then copy /results/merged out.
#   b) copy out and merge locally (needs a pod that mounts the claim, e.g. a
#      sleeping busybox named results-reader):
#        kubectl cp results-reader:/results out/k8s
#        amt-hil campaign merge out/k8s/shard-* --out out/k8s/merged
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: amt-hil-results
spec:
  # ReadWriteMany: the 4 pods may land on different nodes and write at once.
  # On a single-node cluster ReadWriteOnce works too.
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 1Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: amt-hil-campaign
spec:
  completionMode: Indexed   # sets JOB_COMPLETION_INDEX = 0..3 in each pod
  completions: 4
  parallelism: 4
  backoffLimit: 0           # a real failure (config error, crash) is not retried
  podFailurePolicy:
    rules:
      # Evicted/preempted pods are retried and do not count toward backoffLimit.
      - action: Ignore
        onPodConditions:
          - type: DisruptionTarget
      - action: FailJob
        onExitCodes:
          containerName: campaign
          operator: NotIn
          values: [0]
  template:
    spec:
      restartPolicy: Never  # required by podFailurePolicy
      containers:
        - name: campaign
          image: amt-hil:latest   # placeholder, see the header
          # Shell wrapper: exit 12 (campaign ran, some verdicts failed) counts
          # as success, any other non-zero fails the pod. Shell ${...}, not
          # Kubernetes $(...), since sh would read $(...) as a command.
          command:
            - sh
            - -c
            - |
              i=${JOB_COMPLETION_INDEX:?not an Indexed Job pod}
              amt-hil campaign scenarios --shard "$i/4" --out "/results/shard-$i"
              rc=$?
              if [ "$rc" -eq 12 ]; then
                echo "shard $i/4: ran, some verdicts failed (see the merged report)"
                exit 0
              fi
              exit "$rc"
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
          volumeMounts:
            - name: results
              mountPath: /results
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: amt-hil-results
