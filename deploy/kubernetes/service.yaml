# The replicas behind one ClusterIP: only ready pods (/readyz 200) receive requests.
apiVersion: v1
kind: Service
metadata:
  name: evomotion
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: evomotion
    app.kubernetes.io/component: server
  ports:
    - name: http
      port: 80
      targetPort: http
      protocol: TCP
