# Geometry: back-projection, fusion, boxes (CPU).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: geometry
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: geometry
  template:
    metadata:
      labels:
        app.kubernetes.io/name: geometry
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8002"
        prometheus.io/path: /metrics
    spec:
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        fsGroupChangePolicy: OnRootMismatch
      containers:
        - name: geometry
          image: tab/geometry
          args: [tab-geometry]
          envFrom:
            - configMapRef:
                name: tab-env
          env:
            - name: TAB_SERVICE_TOKEN_FILE
              value: /run/secrets/tab/service_token
          ports:
            - name: http
              containerPort: 8002
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: [ALL]
          volumeMounts:
            # The whole volume, never a subPath: only then does the kubelet update the files when the Secret
            # changes (the services re-read them: rotation without a restart).
            - name: secrets
              mountPath: /run/secrets/tab
              readOnly: true
            - name: data
              mountPath: /data
            - name: tmp
              mountPath: /tmp
          resources:
            requests: {cpu: "1", memory: 2Gi}
            limits: {memory: 8Gi}
          startupProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 5
            failureThreshold: 24
          livenessProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          readinessProbe:
            httpGet: {path: /readyz, port: http}
            periodSeconds: 5
            timeoutSeconds: 3
            failureThreshold: 2
      volumes:
        # Created by the operator (docs/security.md, "Kubernetes"); a pod does not start without it.
        - name: secrets
          secret:
            secretName: tab-secrets
            defaultMode: 288  # 0440: owner and the pod's fsGroup (10001) read, nobody writes
            items:
              - key: service_token
                path: service_token
        - name: data
          persistentVolumeClaim:
            claimName: tab-data
        - name: tmp
          emptyDir: {}
---
apiVersion: v1
kind: Service
metadata:
  name: geometry
spec:
  selector:
    app.kubernetes.io/name: geometry
  ports:
    - name: http
      port: 8002
      targetPort: http
