# cadmesh on Kubernetes. NATS itself comes from its official Helm chart:
#   helm repo add nats https://nats-io.github.io/k8s/helm/charts/
#   helm install nats nats/nats --set config.jetstream.enabled=true \
#     --set config.jetstream.fileStore.pvc.size=10Gi
# (service nats:4222 in this namespace). CAD inputs and outputs live on a ReadWriteMany
# volume (claim cad-files) that every pod mounts at /srv/cad.
apiVersion: v1
kind: ConfigMap
metadata:
  name: cadmesh-config
data:
  cadmeshd.toml: |
    listen = "0.0.0.0:50551"
    allow_dirs = ["/srv/cad"]
    cache_size_limit = "40G"
    worker_memory_limit = "6G"
    nats = "nats://nats:4222"
    # Anything but loopback needs a token (or TLS); the health service needs neither.
    token_file = "/etc/cadmesh-token/token"
---
# kubectl create secret generic cadmesh-token --from-literal=token=$(openssl rand -hex 32)
apiVersion: v1
kind: Service
metadata:
  name: cadmeshd
spec:
  selector:
    app: cadmeshd
  ports:
    - name: grpc
      port: 50551
      targetPort: grpc
---
# The editor-facing daemon: sled is single-writer, so one replica with its own volume.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: cadmeshd
spec:
  serviceName: cadmeshd
  replicas: 1
  selector:
    matchLabels:
      app: cadmeshd
  template:
    metadata:
      labels:
        app: cadmeshd
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        fsGroup: 10001
      containers:
        - name: cadmeshd
          image: cadmesh:latest
          args: ["--config", "/etc/cadmesh/cadmeshd.toml", "--data-dir", "/var/lib/cadmesh"]
          ports:
            - name: grpc
              containerPort: 50551
          readinessProbe:
            grpc:
              port: 50551
          livenessProbe:
            grpc:
              port: 50551
            periodSeconds: 20
          resources:
            requests: {cpu: "2", memory: 8Gi}
            limits: {cpu: "8", memory: 32Gi}
          volumeMounts:
            - {name: cache, mountPath: /var/lib/cadmesh}
            - {name: config, mountPath: /etc/cadmesh}
            - {name: token, mountPath: /etc/cadmesh-token, readOnly: true}
            - {name: cad, mountPath: /srv/cad}
      volumes:
        - name: config
          configMap: {name: cadmesh-config}
        - name: token
          # cadmeshd refuses a token file anyone may read (the pod's fsGroup reads it).
          secret: {secretName: cadmesh-token, defaultMode: 0440}
        - name: cad
          persistentVolumeClaim: {claimName: cad-files}
  volumeClaimTemplates:
    - metadata:
        name: cache
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 50Gi}
---
# Farm nodes: stateless but for a cache on an emptyDir (content-addressed; losing it costs a
# re-read of the STEP file, never a wrong result).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: cadmesh-farm
spec:
  replicas: 2
  selector:
    matchLabels:
      app: cadmesh-farm
  template:
    metadata:
      labels:
        app: cadmesh-farm
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        fsGroup: 10001
      containers:
        - name: cadmeshd
          image: cadmesh:latest
          args: ["--config", "/etc/cadmesh/cadmeshd.toml", "--data-dir", "/var/lib/cadmesh", "--farm"]
          ports:
            - name: grpc
              containerPort: 50551
          readinessProbe:
            grpc:
              port: 50551
          livenessProbe:
            grpc:
              port: 50551
            periodSeconds: 20
          resources:
            requests: {cpu: "4", memory: 12Gi}
            limits: {cpu: "4", memory: 24Gi}
          volumeMounts:
            - {name: cache, mountPath: /var/lib/cadmesh}
            - {name: config, mountPath: /etc/cadmesh}
            - {name: token, mountPath: /etc/cadmesh-token, readOnly: true}
            - {name: cad, mountPath: /srv/cad}
      volumes:
        - name: cache
          emptyDir: {sizeLimit: 40Gi}
        - name: config
          configMap: {name: cadmesh-config}
        - name: token
          # cadmeshd refuses a token file anyone may read (the pod's fsGroup reads it).
          secret: {secretName: cadmesh-token, defaultMode: 0440}
        - name: cad
          persistentVolumeClaim: {claimName: cad-files}
---
# Scale farm nodes on the jobs waiting in the JetStream consumer (KEDA's NATS JetStream
# scaler): one node per 4 pending jobs, 1 to 10 nodes.
apiVersion: keda.sh/v1alpha1
kind: ScaledObject
metadata:
  name: cadmesh-farm
spec:
  scaleTargetRef:
    name: cadmesh-farm
  minReplicaCount: 1
  maxReplicaCount: 10
  triggers:
    - type: nats-jetstream
      metadata:
        natsServerMonitoringEndpoint: "nats.default.svc.cluster.local:8222"
        account: "$G"
        stream: CADMESH_JOBS
        consumer: cadmesh-farm
        lagThreshold: "4"
